//! Gradient reports: what a researcher prints to see where a gradient went.

use crate::{Real, Tape, Var};
use std::fmt;

/// One line of a [`Report`].
#[derive(Clone, Debug, PartialEq)]
pub struct ReportRow {
    /// The node's position on the tape.
    pub index: usize,
    /// The op that made it (`"param"`, `"linear"`, ...).
    pub op: &'static str,
    /// Its name, if any.
    pub name: Option<String>,
    /// `(rows, cols)`.
    pub shape: (usize, usize),
    /// Frobenius norm of the value.
    pub value_norm: Real,
    /// Frobenius norm of the kept gradient, if one was kept.
    pub grad_norm: Option<Real>,
}

/// A table of nodes with their value and gradient norms; `Display` prints it aligned.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Report {
    /// The rows, in tape order.
    pub rows: Vec<ReportRow>,
}

impl Tape {
    /// A report of every node on the tape.
    pub fn report(&self) -> Report {
        self.report_where(|_, _| true)
    }

    /// A report of the nodes that are named or have a kept gradient: parameters, named
    /// intermediates, retained nodes. This is usually the interesting part.
    pub fn report_named(&self) -> Report {
        self.report_where(|t, v| t.name_of(v).is_some() || t.grad(v).is_some())
    }

    fn report_where(&self, keep: impl Fn(&Tape, Var) -> bool) -> Report {
        let norm = |m: &crate::Mat| m.iter().map(|x| x * x).sum::<Real>().sqrt();
        let rows = (0..self.len())
            .map(|i| Var(i as u32))
            .filter(|&v| keep(self, v))
            .map(|v| ReportRow {
                index: v.index(),
                op: self.op_name(v),
                name: self.name_of(v).map(str::to_owned),
                shape: self.shape(v),
                value_norm: norm(self.value(v)),
                grad_norm: self.grad(v).map(norm),
            })
            .collect();
        Report { rows }
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let w = self
            .rows
            .iter()
            .filter_map(|r| r.name.as_ref().map(String::len))
            .max()
            .unwrap_or(0)
            .max(4);
        writeln!(
            f,
            "{:>5}  {:<16} {:<w$} {:>11} {:>12} {:>12}",
            "node", "op", "name", "shape", "|value|", "|grad|"
        )?;
        for r in &self.rows {
            let shape = format!("{}×{}", r.shape.0, r.shape.1);
            let grad = r
                .grad_norm
                .map_or_else(|| "-".to_string(), |g| format!("{g:.5e}"));
            writeln!(
                f,
                "{:>5}  {:<16} {:<w$} {:>11} {:>12.5e} {:>12}",
                r.index,
                r.op,
                r.name.as_deref().unwrap_or(""),
                shape,
                r.value_norm,
                grad
            )?;
        }
        Ok(())
    }
}
