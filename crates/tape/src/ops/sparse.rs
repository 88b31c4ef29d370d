//! Products with a sparse constant input: `Y = X·Wᵀ (+ b)` where `X` is data (no gradient)
//! that is mostly zero, as predator–prey's 0/1 observations and states and the one-hot
//! parts of every agent input are (about 5 % nonzero in collected batches).
//!
//! The plain formulation is the dense product of `ops/matmul.rs`; [`Tape::linear`] and
//! [`Tape::matmul_t`] take this path by themselves when the input qualifies
//! ([`SparseRows::of`]), and [`Tape::set_sparse_inputs`] turns it off. Forward, each row of
//! `Y` is a sum of the weight columns its nonzeros select; backward, `∂L/∂W = Gᵀ·X` adds
//! `v·G[r, :]` into column `j` of the gradient for every nonzero `X[r, j] = v`. Both cost
//! `nnz·n` multiply-adds instead of `m·k·n`.
//!
//! **The same numbers as the dense product, bit for bit.** `matrixmultiply` accumulates
//! every output element in one register, over the shared dimension in ascending order and in
//! blocks of [`KC`], adding each block's sum into the output; with FMA when the kernel it
//! picked has it. A zero term adds exactly nothing to such a sum (`fma(0, w, s) = s` for
//! finite `w`), so these kernels skip the zeros and otherwise add in the same order, with
//! the same blocks and the same rounding. The exceptions are non-finite weights or
//! gradients, where `0·∞` would have made NaN: the forward path checks the weight and falls
//! back to the dense product; a non-finite upstream gradient already makes the bias
//! gradient and the global norm non-finite, which the driver reports.
//! `tests/sparse_inputs.rs` compares both paths value for value and gradient for gradient.

use super::sl;
use crate::{Mat, Real, Var};
use std::sync::Arc;

/// The block length of `matrixmultiply`'s shared dimension (its `S_KC`/`D_KC`): partial
/// sums are added into the output once per block of this many terms.
pub(crate) const KC: usize = 256;

/// Inputs at most this dense take the sparse path: at 5 % it does about a tenth of the
/// dense product's time; near 20 % the two cost about the same (`benches/tape.rs`,
/// `tape/linear_input`).
pub const SPARSE_MAX_DENSITY: f64 = 0.15;

/// Inputs smaller than this many entries stay dense (nothing to win).
const SPARSE_MIN_ENTRIES: usize = 8192;

/// Products narrower than this many outputs stay dense: finding the nonzeros costs a few
/// nanoseconds per input entry, about what the dense product spends on an entry for 32
/// outputs (QPLEX's one-hot actions feed products of width 4–8, where the scan cost more
/// than it saved).
pub(crate) const SPARSE_MIN_OUTPUTS: usize = 32;

/// A constant input kept as its nonzeros, row by row (compressed sparse rows).
#[derive(Debug)]
pub(crate) struct SparseRows {
    /// Row `r`'s nonzeros are entries `offsets[r]..offsets[r + 1]` of `cols` and `vals`.
    offsets: Vec<u32>,
    /// Column of each nonzero, ascending within a row.
    cols: Vec<u32>,
    /// Value of each nonzero.
    vals: Vec<Real>,
    /// Columns of the dense matrix (`k`).
    width: usize,
}

impl SparseRows {
    /// The nonzeros of `x`, if `x` is large enough and at most [`SPARSE_MAX_DENSITY`] dense
    /// (NaN counts as nonzero, so it reaches the output as in the dense product).
    pub(crate) fn of(x: &Mat) -> Option<SparseRows> {
        let (m, k) = x.dim();
        if m * k < SPARSE_MIN_ENTRIES || m >= u32::MAX as usize || m * k >= u32::MAX as usize {
            return None;
        }
        // One pass, without branches (at 5–15 % density a branch per entry mispredicts
        // often): every entry is written to the next free slot, which advances only past a
        // nonzero. The pass stops as soon as the input is too dense, so the lists need room
        // for the budget plus one row plus the spare slot a trailing zero's write takes.
        let budget = (SPARSE_MAX_DENSITY * (m * k) as f64) as usize;
        let room = budget + k + 1;
        // The lists are not zeroed first: only the slots written are ever read.
        let mut offsets = Vec::with_capacity(m + 1);
        let (mut cols, mut vals) = (Vec::<u32>::with_capacity(room), Vec::with_capacity(room));
        let (cs, vs) = (cols.spare_capacity_mut(), vals.spare_capacity_mut());
        let mut n = 0;
        offsets.push(0);
        // A hidden layer after ReLU is about half zeros: its first 16384 entries tell (an
        // input dense only at its start takes the dense product, which is merely slower).
        let mut early = true;
        for (r, row) in sl(x).chunks_exact(k).enumerate() {
            for (j, &v) in row.iter().enumerate() {
                cs[n].write(j as u32);
                vs[n].write(v);
                n += usize::from(v != 0.0);
            }
            offsets.push(n as u32);
            let seen = (r + 1) * k;
            if n > budget {
                return None;
            }
            if early && seen >= 16384 {
                early = false;
                if n as f64 > 2.0 * SPARSE_MAX_DENSITY * seen as f64 {
                    return None;
                }
            }
        }
        // SAFETY: slots `0..n` were all written: slot `i` was written while the next free
        // slot was `i`, before that advanced past it; the capacity is `room ≥ n`.
        unsafe {
            cols.set_len(n);
            vals.set_len(n);
        }
        // No shrinking (a copy): the capacity past the nonzeros is never written.
        Some(SparseRows {
            offsets,
            cols,
            vals,
            width: k,
        })
    }

    /// [`SparseRows::of`] written plainly, a branch per entry: the reference of the
    /// branch-free copy (test below).
    #[cfg(test)]
    fn of_plain(x: &Mat) -> Option<SparseRows> {
        let k = x.ncols();
        Self::of(x)?;
        let mut rows = SparseRows {
            offsets: vec![0],
            cols: Vec::new(),
            vals: Vec::new(),
            width: k,
        };
        for row in sl(x).chunks_exact(k) {
            for (j, &v) in row.iter().enumerate() {
                if v != 0.0 {
                    rows.cols.push(j as u32);
                    rows.vals.push(v);
                }
            }
            rows.offsets.push(rows.cols.len() as u32);
        }
        Some(rows)
    }

    /// The number of nonzeros.
    pub(crate) fn nonzeros(&self) -> usize {
        self.cols.len()
    }

    /// Rows `m`.
    pub(crate) fn rows(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Row `r`'s columns and values.
    fn row(&self, r: usize) -> (&[u32], &[Real]) {
        let (a, b) = (self.offsets[r] as usize, self.offsets[r + 1] as usize);
        (&self.cols[a..b], &self.vals[a..b])
    }
}

/// How the kernels below must round to match the product kernel `matrixmultiply` picks on
/// this CPU: fused multiply-adds (compiled for AVX2 + FMA where the CPU has them, which
/// every AVX-512 CPU does) or a separate multiply and add.
#[derive(Clone, Copy)]
enum Kernel {
    /// FMA, in code compiled for AVX2 + FMA.
    #[cfg(target_arch = "x86_64")]
    Avx2Fma,
    /// FMA, in portable code (aarch64's NEON kernels fuse too).
    #[cfg_attr(target_arch = "x86_64", allow(dead_code))]
    Fused,
    /// A multiply, then an add.
    #[cfg_attr(target_arch = "aarch64", allow(dead_code))]
    Unfused,
}

fn kernel() -> Kernel {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("fma") && std::is_x86_feature_detected!("avx2") {
            Kernel::Avx2Fma
        } else {
            Kernel::Unfused
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        Kernel::Fused
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        Kernel::Unfused
    }
}

/// `acc[o] += v·w[o]`, rounded like the dense kernel (fused or not).
#[inline(always)]
fn axpy<const FUSED: bool>(acc: &mut [Real], v: Real, w: &[Real]) {
    for (a, &w) in acc.iter_mut().zip(w) {
        *a = if FUSED { v.mul_add(w, *a) } else { *a + v * w };
    }
}

/// Whether every weight is finite (else the dense product must run: `0·∞` is NaN there).
pub(crate) fn all_finite(w: &Mat) -> bool {
    sl(w).iter().all(|v| v.is_finite())
}

/// `out = [X T]·Wᵀ` (or `out += …` when `accumulate`) for `W: n × k`, the sparse `X` and
/// an optional dense tail `T` of the input's last columns (e.g. `[s, q]`: the state is data,
/// the utilities are not). `wt` is scratch for `Wᵀ` (`k·n` entries), `acc` for one output
/// row (`n`); their contents are overwritten.
pub(crate) fn forward(
    x: &SparseRows,
    tail: Option<&Mat>,
    w: &Mat,
    out: &mut Mat,
    accumulate: bool,
    wt: &mut [Real],
    acc: &mut [Real],
) {
    let dense_tail = tail.map_or(0, |t| t.len());
    crate::flops::count(2 * ((x.nonzeros() + dense_tail) * w.nrows()) as u64);
    match kernel() {
        // SAFETY: `kernel()` chose this only where the CPU has AVX2 and FMA.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2Fma => unsafe { forward_avx2(x, tail, w, out, accumulate, wt, acc) },
        Kernel::Fused => forward_impl::<true>(x, tail, w, out, accumulate, wt, acc),
        Kernel::Unfused => forward_impl::<false>(x, tail, w, out, accumulate, wt, acc),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn forward_avx2(
    x: &SparseRows,
    tail: Option<&Mat>,
    w: &Mat,
    out: &mut Mat,
    accumulate: bool,
    wt: &mut [Real],
    acc: &mut [Real],
) {
    forward_impl::<true>(x, tail, w, out, accumulate, wt, acc)
}

#[inline(always)]
fn forward_impl<const FUSED: bool>(
    x: &SparseRows,
    tail: Option<&Mat>,
    w: &Mat,
    out: &mut Mat,
    accumulate: bool,
    wt: &mut [Real],
    acc: &mut [Real],
) {
    let (n, k) = w.dim();
    let ka = x.width;
    let kb = tail.map_or(0, |t| t.ncols());
    debug_assert_eq!(k, ka + kb);
    let tail = tail.map(sl);
    debug_assert!(wt.len() == k * n && acc.len() == n);
    for (o, row) in sl(w).chunks_exact(k).enumerate() {
        for (j, &v) in row.iter().enumerate() {
            wt[j * n + o] = v;
        }
    }
    let out = out.as_slice_mut().expect("standard layout");
    for (r, y) in out.chunks_exact_mut(n).enumerate() {
        let (cols, vals) = x.row(r);
        let mut p = 0;
        for (block, start) in (0..k).step_by(KC).enumerate() {
            let end = (start + KC).min(k);
            acc.fill(0.0);
            while p < cols.len() && (cols[p] as usize) < end {
                let j = cols[p] as usize;
                axpy::<FUSED>(acc, vals[p], &wt[j * n..(j + 1) * n]);
                p += 1;
            }
            if let Some(tail) = tail {
                // The dense columns, all of them, in order (they come after every sparse one).
                for j in start.max(ka)..end {
                    let v = tail[r * kb + j - ka];
                    axpy::<FUSED>(acc, v, &wt[j * n..(j + 1) * n]);
                }
            }
            if block == 0 && !accumulate {
                y.copy_from_slice(acc);
            } else {
                for (y, &a) in y.iter_mut().zip(acc.iter()) {
                    *y += a;
                }
            }
        }
    }
}

/// `d = Gᵀ·X` (`fresh`: `d` holds garbage and is overwritten) or `d += Gᵀ·X`, for
/// `G: m × n`, into the first `k` columns of `d: n × ld`. `part` is scratch for one
/// block's `(Gᵀ·X)ᵀ` (`k·n`).
pub(crate) fn weight_grad(x: &SparseRows, g: &Mat, d: &mut Mat, fresh: bool, part: &mut [Real]) {
    crate::flops::count(2 * (x.nonzeros() * g.ncols()) as u64);
    match kernel() {
        // SAFETY: `kernel()` chose this only where the CPU has AVX2 and FMA.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2Fma => unsafe { weight_grad_avx2(x, g, d, fresh, part) },
        Kernel::Fused => weight_grad_impl::<true>(x, g, d, fresh, part),
        Kernel::Unfused => weight_grad_impl::<false>(x, g, d, fresh, part),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn weight_grad_avx2(x: &SparseRows, g: &Mat, d: &mut Mat, fresh: bool, part: &mut [Real]) {
    weight_grad_impl::<true>(x, g, d, fresh, part)
}

#[inline(always)]
fn weight_grad_impl<const FUSED: bool>(
    x: &SparseRows,
    g: &Mat,
    d: &mut Mat,
    fresh: bool,
    part: &mut [Real],
) {
    let (m, n) = g.dim();
    let k = x.width;
    let ld = d.ncols();
    debug_assert!(d.nrows() == n && ld >= k);
    debug_assert_eq!(m, x.rows());
    debug_assert_eq!(part.len(), k * n);
    let gs = sl(g);
    let d = d.as_slice_mut().expect("standard layout");
    // The dense product's shared dimension is the rows of X: blocks of KC rows.
    for (block, start) in (0..m.max(1)).step_by(KC).enumerate() {
        let end = (start + KC).min(m);
        part.fill(0.0);
        for r in start..end {
            let (cols, vals) = x.row(r);
            let grow = &gs[r * n..(r + 1) * n];
            for (&j, &v) in cols.iter().zip(vals) {
                let j = j as usize;
                axpy::<FUSED>(&mut part[j * n..(j + 1) * n], v, grow);
            }
        }
        let overwrite = block == 0 && fresh;
        for j in 0..k {
            let pj = &part[j * n..(j + 1) * n];
            for (o, &p) in pj.iter().enumerate() {
                let t = &mut d[o * ld + j];
                *t = if overwrite { p } else { *t + p };
            }
        }
    }
}

/// What the backward rule of a sparse-input product needs.
#[derive(Debug)]
pub(crate) struct SparseLinear {
    /// The sparse constant part's nonzeros.
    pub(crate) rows: Arc<SparseRows>,
    /// The input node (the sparse constant, or the concatenation `[X T]`).
    pub(crate) x: Var,
    /// The dense tail `T` of the input, when the input is `[X T]`: its gradient is the
    /// last columns of `G·W`.
    pub(crate) tail: Option<Var>,
    /// The weight `W: n × k`.
    pub(crate) w: Var,
    /// The bias, if any.
    pub(crate) b: Option<Var>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `m × k` matrix with about `density` of its entries nonzero (some of them NaN or
    /// ±∞, which count as nonzeros), the rest `+0` or `−0` (which do not).
    fn input(m: usize, k: usize, density: f64, seed: u64) -> Mat {
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        Mat::from_shape_fn((m, k), |_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let u = (x >> 11) as f64 / (1u64 << 53) as f64;
            if u >= density {
                return if x & 1 == 0 { 0.0 } else { -0.0 };
            }
            match x % 50 {
                0 => Real::NAN,
                1 => Real::INFINITY,
                _ => (u * 8.0 - 0.1) as Real,
            }
        })
    }

    #[test]
    fn the_branch_free_scan_finds_the_plain_scans_nonzeros() {
        for (m, k, d, seed) in [
            (512, 89, 0.05, 1),
            (300, 97, 0.14, 2),
            (97, 300, 0.01, 3),
            (1024, 9, 0.1, 4),
            (64, 200, 0.0, 5),
        ] {
            let x = input(m, k, d, seed);
            let (a, b) = (
                SparseRows::of(&x).unwrap(),
                SparseRows::of_plain(&x).unwrap(),
            );
            assert_eq!(a.offsets, b.offsets, "{m}×{k}");
            assert_eq!(a.cols, b.cols, "{m}×{k}");
            let bits = |v: &[Real]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a.vals), bits(&b.vals), "{m}×{k}");
            assert_eq!(a.width, k);
            if d > 0.0 {
                assert!(a.nonzeros() > 0);
            }
        }
        // Too dense: neither takes the sparse path.
        assert!(SparseRows::of(&input(512, 89, 0.5, 6)).is_none());
    }
}
