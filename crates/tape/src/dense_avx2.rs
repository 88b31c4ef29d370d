//! Our dense `f32` kernel for AVX2 + FMA: `C = A·B` or `C = C + A·B` with matrixmultiply's
//! arithmetic (see `dense.rs` and its [`reference_gemm`](crate::dense::reference_gemm)).
//!
//! matrixmultiply packs both operands of every call into contiguous blocks. At our shapes
//! `A` is the large operand (a batch of activations or gradients, `B` is a weight matrix)
//! and packing it was a tenth of a QMIX-OVI update. Here:
//! - a row-major `A` is read where it lies: the 6 × 16 tile broadcasts `A[i, l]` from six
//!   row streams and multiplies it into two 8-wide vectors of `B`'s row `l`;
//! - `B` is copied, one block of [`KC`] rows at a time, into panels of 16 columns that are
//!   contiguous over `l` (`B` is small, and read in place its power-of-two row strides
//!   alias in the L1 cache);
//! - an `A` given as a transposed view (`Gᵀ` in a weight gradient `Gᵀ·X`) is copied into
//!   6-row panels, which for such a view is a copy of six contiguous values per `l`.
//!
//! Each output element is accumulated in one register lane from zero, one fused
//! multiply-add per term in ascending `l`, for one block of `KC` terms, then added into
//! `C` — the order matrixmultiply uses, whatever order the tiles are visited in.

use crate::dense::KC;
use std::arch::x86_64::{
    __m256, _mm256_add_ps, _mm256_broadcast_ss, _mm256_fmadd_ps, _mm256_loadu_ps,
    _mm256_setzero_ps, _mm256_storeu_ps, _mm_loadu_ps, _mm_storeu_ps,
};
use std::cell::RefCell;

/// Rows of the register tile.
const MR: usize = 6;
/// Columns of the register tile (two AVX2 vectors).
const NR: usize = 16;
/// Rows of `A` whose tiles run against one panel of `B` before the next panel.
const MC: usize = 96;

thread_local! {
    /// Scratch for the packed `B` block and the packed `A` rows, reused from call to call.
    static SCRATCH: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// `C = A·B` (`accumulate == false`), `C = C + A·B`, or `C = A·B + 1·biasᵀ` (a `bias` of
/// `n` values, without `accumulate`) for `A: m×k`, `B: k×n`, `C: m×n`, each matrix given
/// by its first element and its (row, column) strides in elements; `C`'s column stride is
/// 1 (or `n = 1`). The bias gives the bits of matrixmultiply's `β = 1` on a `C` whose rows
/// hold the bias, without writing those rows first.
///
/// # Safety
/// The pointers and strides must describe matrices of those shapes inside live
/// allocations (and `bias` `n` values), `C` must not overlap `A`, `B` or `bias`, and the
/// CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn sgemm(
    (m, k, n): (usize, usize, usize),
    (a, rsa, csa): (*const f32, isize, isize),
    (b, rsb, csb): (*const f32, isize, isize),
    accumulate: bool,
    bias: Option<*const f32>,
    (c, rsc): (*mut f32, isize),
) {
    debug_assert!(
        !(accumulate && bias.is_some()),
        "a bias is added by the first block"
    );
    let bias = bias.unwrap_or(std::ptr::null());
    SCRATCH.with(|scratch| {
        let (b_store, a_store) = &mut *scratch.borrow_mut();
        let panels = n.div_ceil(NR);
        let kc_max = KC.min(k);
        let packed_b = aligned(b_store, kc_max * NR * panels);
        let packed_a = if csa != 1 {
            aligned(a_store, kc_max * MC)
        } else {
            &mut [][..]
        };
        let mut k0 = 0;
        while k0 < k {
            let kc = KC.min(k - k0);
            let into = accumulate || k0 > 0;
            // SAFETY (both blocks): offsets stay inside the matrices the caller described;
            // the scratch buffers were sized above for `kc ≤ kc_max` rows.
            let b_blk = unsafe { b.offset(k0 as isize * rsb) };
            let a_blk = unsafe { a.offset(k0 as isize * csa) };
            for p in 0..panels {
                let cols = NR.min(n - p * NR);
                let dst = &mut packed_b[p * kc * NR..(p + 1) * kc * NR];
                unsafe { pack_b_panel(b_blk, rsb, csb, p * NR, cols, kc, dst) };
            }
            let mut i_blk = 0;
            while i_blk < m {
                let i_end = (i_blk + MC).min(m);
                // The A rows of this block: in place, or packed as 6-row panels.
                let (a_rows, ars, acs) = if csa == 1 {
                    (unsafe { a_blk.offset(i_blk as isize * rsa) }, rsa, 1)
                } else {
                    unsafe { pack_a_rows(a_blk, rsa, csa, i_end - i_blk, i_blk, kc, packed_a) };
                    (packed_a.as_ptr(), 1, MR as isize)
                };
                for p in 0..panels {
                    let cols = NR.min(n - p * NR);
                    let bp = packed_b[p * kc * NR..].as_ptr();
                    let mut i0 = 0;
                    while i_blk + i0 < i_end {
                        let rows = MR.min(i_end - i_blk - i0);
                        // Packed A panels start every `kc·MR` values; in place, every row.
                        let ap = if csa == 1 {
                            unsafe { a_rows.offset(i0 as isize * ars) }
                        } else {
                            unsafe { a_rows.add(i0 * kc) }
                        };
                        let cp =
                            unsafe { c.offset((i_blk + i0) as isize * rsc + (p * NR) as isize) };
                        let bias = if bias.is_null() {
                            bias
                        } else {
                            unsafe { bias.add(p * NR) }
                        };
                        let t = Tile {
                            kc,
                            a: ap,
                            rsa: ars,
                            csa: acs,
                            b: bp,
                            c: cp,
                            rsc,
                            cols,
                            into,
                            bias,
                        };
                        unsafe {
                            match rows {
                                6 => tile::<6>(t),
                                5 => tile::<5>(t),
                                4 => tile::<4>(t),
                                3 => tile::<3>(t),
                                2 => tile::<2>(t),
                                _ => tile::<1>(t),
                            }
                        }
                        i0 += MR;
                    }
                }
                i_blk = i_end;
            }
            k0 += kc;
        }
    });
}

/// The first `len` values of `store` from a 64-byte boundary on (grown as needed), so that
/// a panel row of [`NR`] values is one cache line and no vector load splits two.
fn aligned(store: &mut Vec<f32>, len: usize) -> &mut [f32] {
    const LANES: usize = 64 / std::mem::size_of::<f32>();
    if store.len() < len + LANES {
        store.resize(len + LANES, 0.0);
    }
    let skip = store.as_ptr().align_offset(64).min(LANES);
    &mut store[skip..skip + len]
}

/// Copies columns `j0 .. j0 + cols` of the `kc` rows of `B` at `b` into `dst` as `kc` rows
/// of [`NR`] values, zero past `cols`.
///
/// # Safety
/// `b`, `rsb`, `csb` describe a matrix with at least `kc` rows and `j0 + cols` columns.
#[target_feature(enable = "avx2,fma")]
unsafe fn pack_b_panel(
    b: *const f32,
    rsb: isize,
    csb: isize,
    j0: usize,
    cols: usize,
    kc: usize,
    dst: &mut [f32],
) {
    debug_assert!(dst.len() >= kc * NR);
    if csb == 1 && cols == NR {
        for (l, row) in dst.chunks_exact_mut(NR).take(kc).enumerate() {
            // SAFETY: row `l`, columns `j0 .. j0 + NR`, inside `B` (caller); `row` holds NR.
            // (Two vector moves: `copy_from_slice` became a call to memmove per row.)
            unsafe {
                let src = b.offset(l as isize * rsb).add(j0);
                _mm256_storeu_ps(row.as_mut_ptr(), _mm256_loadu_ps(src));
                _mm256_storeu_ps(row.as_mut_ptr().add(8), _mm256_loadu_ps(src.add(8)));
            }
        }
    } else {
        // Column `j` of the panel is a row of `W` when `B = Wᵀ`: walk it contiguously.
        for j in 0..NR {
            for l in 0..kc {
                dst[l * NR + j] = if j < cols {
                    // SAFETY: element `(l, j0 + j)` of `B` (caller), `j < cols`.
                    unsafe { *b.offset(l as isize * rsb + (j0 + j) as isize * csb) }
                } else {
                    0.0
                };
            }
        }
    }
}

/// Copies the `rows` rows of `A` starting at row `i_blk` (of the block at `a`, `kc` columns)
/// into `dst` as panels of [`MR`] rows, each panel `kc` groups of `MR` values.
///
/// # Safety
/// `a`, `rsa`, `csa` describe a matrix with rows `i_blk .. i_blk + rows` and `kc` columns.
#[target_feature(enable = "avx2,fma")]
unsafe fn pack_a_rows(
    a: *const f32,
    rsa: isize,
    csa: isize,
    rows: usize,
    i_blk: usize,
    kc: usize,
    dst: &mut [f32],
) {
    let full = if rsa == 1 { rows / MR } else { 0 };
    assert!(dst.len() >= rows.div_ceil(MR) * MR * kc);
    if full > 0 {
        // A transposed view: column `l` of the block is contiguous (a row of `G` in
        // `Gᵀ·X`); walk it once and deal six values to each panel.
        let out = dst.as_mut_ptr();
        for l in 0..kc {
            // SAFETY: rows `i_blk .. i_blk + full·MR` of column `l` of `A` (caller); panel
            // `q` holds `kc·MR` values from `q·MR·kc`, inside `dst` (asserted).
            unsafe {
                let s = a.offset(l as isize * csa + i_blk as isize);
                for q in 0..full {
                    let d = out.add(q * MR * kc + l * MR);
                    let v = s.add(q * MR);
                    _mm_storeu_ps(d, _mm_loadu_ps(v));
                    *d.add(4) = *v.add(4);
                    *d.add(5) = *v.add(5);
                }
            }
        }
    }
    let mut i0 = full * MR;
    while i0 < rows {
        let r = MR.min(rows - i0);
        let panel = &mut dst[i0 * kc..(i0 + MR) * kc];
        // SAFETY: row `i_blk + i0` of `A` (caller).
        let src = unsafe { a.offset((i_blk + i0) as isize * rsa) };
        for l in 0..kc {
            let out = &mut panel[l * MR..l * MR + r];
            for (i, o) in out.iter_mut().enumerate() {
                // SAFETY: element `(i_blk + i0 + i, l)` of `A`, `i < r` (caller).
                *o = unsafe { *src.offset(i as isize * rsa + l as isize * csa) };
            }
        }
        i0 += MR;
    }
}

/// One register tile's operands.
#[derive(Clone, Copy)]
struct Tile {
    /// Terms in this block.
    kc: usize,
    /// `A[i0, l0]`, with the strides of the rows read (in place or packed).
    a: *const f32,
    rsa: isize,
    csa: isize,
    /// The packed `B` panel: `kc` rows of [`NR`] values.
    b: *const f32,
    /// `C[i0, j0]` and its row stride.
    c: *mut f32,
    rsc: isize,
    /// Columns of the tile that exist (`≤ NR`).
    cols: usize,
    /// Add into `C` (else store into it, as matrixmultiply's `β = 0` does).
    into: bool,
    /// When storing: the bias of the tile's columns to add (as if `C` held the bias rows
    /// and `β = 1`), or null for none.
    bias: *const f32,
}

/// `R` rows × [`NR`] columns of `C` from one block of `kc` terms.
///
/// # Safety
/// The tile's pointers cover `R` rows of `A` over `kc` terms, `kc` rows of the `B` panel
/// and `R × cols` elements of `C`; the CPU has AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn tile<const R: usize>(t: Tile) {
    let mut acc: [[__m256; 2]; R] = [[_mm256_setzero_ps(); 2]; R];
    let (mut ak, mut bk) = (t.a, t.b);
    for _ in 0..t.kc {
        // SAFETY: `bk` walks the panel's `kc` rows of NR values; `ak` walks `kc` columns
        // of `R` rows of `A` (caller).
        let (b0, b1) = unsafe { (_mm256_loadu_ps(bk), _mm256_loadu_ps(bk.add(8))) };
        for (i, row) in acc.iter_mut().enumerate() {
            let av = unsafe { _mm256_broadcast_ss(&*ak.offset(i as isize * t.rsa)) };
            row[0] = _mm256_fmadd_ps(av, b0, row[0]);
            row[1] = _mm256_fmadd_ps(av, b1, row[1]);
        }
        ak = ak.wrapping_offset(t.csa);
        bk = bk.wrapping_add(NR);
    }
    // Into C: `C + s`; or, for the first block of `β = 0`, `s + 0` (matrixmultiply computes
    // `α·s + β·C` with `β·C = +0`, which makes an underflowed `-0` into `+0`) or `s + bias`
    // (what `β = 1` on bias rows gives).
    let init = if t.bias.is_null() || t.cols < NR {
        [_mm256_setzero_ps(); 2]
    } else {
        // SAFETY: the bias has the tile's NR columns (caller).
        unsafe { [_mm256_loadu_ps(t.bias), _mm256_loadu_ps(t.bias.add(8))] }
    };
    for (i, row) in acc.iter().enumerate() {
        // SAFETY: row `i < R` of the tile in `C` (caller).
        let ci = unsafe { t.c.offset(i as isize * t.rsc) };
        if t.cols == NR {
            unsafe {
                let (c0, c1) = if t.into {
                    (_mm256_loadu_ps(ci), _mm256_loadu_ps(ci.add(8)))
                } else {
                    (init[0], init[1])
                };
                _mm256_storeu_ps(ci, _mm256_add_ps(c0, row[0]));
                _mm256_storeu_ps(ci.add(8), _mm256_add_ps(c1, row[1]));
            }
        } else {
            let mut s = [0.0f32; NR];
            unsafe {
                _mm256_storeu_ps(s.as_mut_ptr(), row[0]);
                _mm256_storeu_ps(s.as_mut_ptr().add(8), row[1]);
            }
            for (j, &v) in s.iter().enumerate().take(t.cols) {
                // SAFETY: column `j < cols` of the tile's row in `C` (caller).
                let cj = unsafe { &mut *ci.add(j) };
                let b = if t.bias.is_null() {
                    0.0
                } else {
                    unsafe { *t.bias.add(j) }
                };
                *cj = if t.into { *cj + v } else { v + b };
            }
        }
    }
}
