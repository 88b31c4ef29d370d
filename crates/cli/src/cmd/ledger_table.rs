//! `ovi ledger table`: every run of an experiment in the ledger as a row of a Markdown
//! table ([`summarise`]): its steps, its first and last tests, the mean and range of its
//! last tests, when it first reached each threshold, how many tests were exactly 0, the
//! commit that ran it and its wall and core seconds with their source. The README's
//! per-run tables are this command's output, so they can be checked against the ledger.

use crate::cmd::train::run_error;
use crate::CliError;
use ovi_algo::experiment::ledger::summary::{summarise, Columns, RunSummary};
use ovi_algo::experiment::ledger::LedgerState;
use ovi_algo::experiment::table::{algorithm_of, map_of};

/// The table's rows, one per present entry in the figure's order, with its header.
pub fn table(state: &LedgerState, cols: &Columns) -> Result<String, CliError> {
    let mut rows = Vec::new();
    for e in &state.present {
        rows.push(summarise(e, cols).map_err(run_error)?);
    }
    let order = state.members();
    rows.sort_by_key(|r| {
        order
            .iter()
            .position(|m| m.group == r.group && m.seed == r.seed)
    });
    let mut out = header(cols);
    for r in &rows {
        out.push_str(&row(r, cols));
        out.push('\n');
    }
    Ok(out)
}

/// The header and the separator line.
fn header(cols: &Columns) -> String {
    let mut h = vec![
        "run".to_string(),
        "steps".into(),
        "first test".into(),
        "last test".into(),
        format!("last {}: mean (range)", cols.last),
    ];
    if !cols.extras.is_empty() {
        let names: Vec<String> = cols.extras.iter().map(|k| short(k)).collect();
        h.push(format!("{} (last)", names.join(" / ")));
    }
    if !cols.thresholds.is_empty() {
        let th: Vec<String> = cols.thresholds.iter().map(|&t| num(t, 4)).collect();
        h.push(format!("first ≥ {}", th.join(" / ")));
    }
    h.push("tests after the first at 0".into());
    h.push("commit".into());
    h.push("wall s / core s (source)".into());
    let sep = vec!["---"; h.len()];
    format!("| {} |\n|{}|\n", h.join(" | "), sep.join("|"))
}

/// One run's row.
pub fn row(r: &RunSummary, cols: &Columns) -> String {
    let mut c = vec![
        format!("{} seed {}", name(&r.group), r.seed),
        thousands(r.t_env),
        if r.first.0 == 0 {
            num(r.first.1, 4)
        } else {
            format!("{} (at {})", num(r.first.1, 4), kilo(r.first.0))
        },
        num(r.last.1, 4),
        if r.tail.min == r.tail.max {
            num(r.tail.mean, 2)
        } else {
            format!(
                "{} ({} to {})",
                num(r.tail.mean, 2),
                num(r.tail.min, 4),
                num(r.tail.max, 4)
            )
        },
    ];
    if !cols.extras.is_empty() {
        let v: Vec<String> = r
            .extras
            .iter()
            .map(|x| x.map_or("–".into(), |x| num(x, 4)))
            .collect();
        c.push(v.join(" / "));
    }
    if !cols.thresholds.is_empty() {
        let v: Vec<String> = r
            .reached
            .iter()
            .map(|t| t.map_or("–".into(), kilo))
            .collect();
        c.push(v.join(" / "));
    }
    c.push(format!("{} of {}", r.zeros.0, r.zeros.1));
    match &r.info {
        Some(i) => {
            c.push(format!(
                "`{}`",
                i.git_commit.get(..7).unwrap_or(&i.git_commit)
            ));
            let wall = i.wall_s.map_or("–".into(), |w| thousands(w.round() as u64));
            let core = i.core_s.map_or(String::new(), |s| {
                format!(" / {}", thousands(s.round() as u64))
            });
            c.push(format!("{wall}{core} ({})", i.wall_time_source));
        }
        None => {
            c.push("–".into());
            c.push("– (no run.json)".into());
        }
    }
    format!("| {} |", c.join(" | "))
}

/// A group's name as the paper writes it: the algorithm in capitals (`3m/QMIX-OVI`,
/// `QMIX-OVI@beta=0.1`).
fn name(group: &str) -> String {
    let algo = algorithm_of(group);
    let upper = algo.to_uppercase();
    let rest = group.rsplit('/').next().unwrap_or(group);
    let tail = &rest[algo.len()..];
    match map_of(group) {
        Some(m) => format!("{m}/{upper}{tail}"),
        None => format!("{upper}{tail}"),
    }
}

/// A metric's name without `test_` and `_mean`, in words (`mis-captures`).
fn short(key: &str) -> String {
    let k = key.strip_prefix("test_").unwrap_or(key);
    let k = k.strip_suffix("_mean").unwrap_or(k);
    k.replace('_', "-")
}

/// A number with at most `digits` decimals, trailing zeros dropped, and no `-0`.
fn num(v: f64, digits: usize) -> String {
    let t = format!("{v:.digits$}");
    let t = if t.contains('.') {
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        t
    };
    if t == "-0" {
        "0".into()
    } else {
        t
    }
}

/// `1,000,000`.
fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (k, ch) in s.chars().enumerate() {
        if k > 0 && (s.len() - k).is_multiple_of(3) {
            out.push(',');
        }
        out.push(ch);
    }
    out
}

/// Steps in thousands, rounded (`172k`), from 10,000 on; below that exactly (`250`,
/// `2,250`), so that a short run's steps (the matrix game's tests every 250) are not all
/// written `0k`.
fn kilo(t: u64) -> String {
    if t < 10_000 {
        return thousands(t);
    }
    format!("{}k", (t as f64 / 1000.0).round() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_written_as_the_readme_writes_them() {
        assert_eq!(num(-395.0, 4), "-395");
        assert_eq!(num(38.625, 4), "38.625");
        assert_eq!(num(-0.00001, 4), "0");
        assert_eq!(num(37.123456, 2), "37.12");
        assert_eq!(thousands(1_000_000), "1,000,000");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(1_000), "1,000");
        assert_eq!(kilo(171_500), "172k");
        assert_eq!(kilo(10_000), "10k");
        assert_eq!(kilo(0), "0");
        assert_eq!(kilo(250), "250");
        assert_eq!(kilo(2_250), "2,250");
    }

    #[test]
    fn group_names_put_the_algorithm_in_capitals() {
        assert_eq!(name("qmix-ovi"), "QMIX-OVI");
        assert_eq!(name("5m_vs_6m/cw-qmix"), "5m_vs_6m/CW-QMIX");
        assert_eq!(name("qmix-ovi@beta=0.1"), "QMIX-OVI@beta=0.1");
        assert_eq!(short("test_mis_captures_mean"), "mis-captures");
    }
}
