//! Dense products: which kernel computes `C = A·B (+ C)`, and the arithmetic every kernel
//! must reproduce.
//!
//! Every product of the stack goes through [`crate::flops::gemm`]. By default it calls
//! `matrixmultiply` (through `ndarray::linalg::general_mat_mul`), which copies ("packs")
//! both operands into blocks before its 8 × 8 kernel runs. On a CPU with AVX2 and FMA but
//! without AVX-512, `f32` products with `α = 1` and `β ∈ {0, 1}` take our own kernel
//! instead (`dense_avx2.rs`): a 6 × 16 register tile that reads a row-major `A` where it
//! lies, packs only the small `B` (the weights, in the forward products) and `Gᵀ` when `A`
//! is a transposed view. At the shapes of the paper it runs 1.0–1.27× matrixmultiply's
//! speed (`docs/07-performance.md`). Where AVX-512 is present, matrixmultiply's AVX-512
//! kernel runs as before; without FMA, matrixmultiply's unfused kernels do.
//!
//! **The same numbers, bit for bit.** The kernel does exactly matrixmultiply's arithmetic,
//! which [`reference_gemm`] spells out as three plain loops: each output element is summed
//! in one accumulator that starts at zero, over the shared dimension in ascending order,
//! one fused multiply-add per term, in blocks of [`KC`] terms; each block's sum is then
//! added into the output with one rounding (into `+0` for the first block when `β = 0`). The
//! order in which tiles of the output are visited does not enter any element's value, so
//! the two kernels agree exactly; `tests/dense_kernel.rs` checks it over shapes, strides and
//! both `β`, and the behaviour fixtures (13 short training runs) did not change a byte.

use crate::Real;
use std::sync::atomic::{AtomicU8, Ordering};

/// Terms per block of the shared dimension: matrixmultiply's `S_KC`. A block's sum is
/// added into the output once.
pub const KC: usize = 256;

/// The kernel that computes the stack's dense products.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DenseKernel {
    /// `matrixmultiply`'s kernels, picked by its own run-time detection (AVX-512, AVX2+FMA,
    /// AVX, SSE2 or portable).
    Matrixmultiply,
    /// Ours: AVX2 + FMA, a 6 × 16 tile, `A` read in place (`f32`, `α = 1`, `β ∈ {0, 1}`;
    /// every other product still goes to matrixmultiply).
    Avx2Fma6x16,
}

impl DenseKernel {
    /// A short name for bench output.
    pub fn name(self) -> &'static str {
        match self {
            DenseKernel::Matrixmultiply => "matrixmultiply",
            DenseKernel::Avx2Fma6x16 => "ovi avx2+fma 6x16 (A unpacked)",
        }
    }
}

/// 0: not yet decided; 1: matrixmultiply; 2: ours.
static CHOICE: AtomicU8 = AtomicU8::new(0);

fn detect() -> DenseKernel {
    #[cfg(target_arch = "x86_64")]
    {
        // matrixmultiply's AVX-512 kernel stays where it runs (we have not measured ours
        // against it); ours needs FMA to round as matrixmultiply's FMA kernel does.
        if avx2_fma() && !std::is_x86_feature_detected!("avx512f") {
            return DenseKernel::Avx2Fma6x16;
        }
    }
    DenseKernel::Matrixmultiply
}

/// The kernel that `f32` products take on this machine (for the `f64` build every product
/// goes to matrixmultiply, whatever this says).
pub fn kernel() -> DenseKernel {
    match CHOICE.load(Ordering::Relaxed) {
        1 => DenseKernel::Matrixmultiply,
        2 => DenseKernel::Avx2Fma6x16,
        _ => {
            let k = detect();
            set_kernel(k);
            k
        }
    }
}

/// Chooses the kernel for every thread (benches compare the two in one run). Asking for
/// [`DenseKernel::Avx2Fma6x16`] on a CPU without AVX2 and FMA chooses matrixmultiply.
pub fn set_kernel(k: DenseKernel) {
    let k = if k == DenseKernel::Avx2Fma6x16 && !avx2_fma() {
        DenseKernel::Matrixmultiply
    } else {
        k
    };
    let v = match k {
        DenseKernel::Matrixmultiply => 1,
        DenseKernel::Avx2Fma6x16 => 2,
    };
    CHOICE.store(v, Ordering::Relaxed);
}

/// [`set_kernel`] by the kernel's [`DenseKernel::name`] or a short form: `matrixmultiply`
/// or `mm`; `ovi`, `own` or `avx2`. For benches (`OVI_BENCH_DENSE=mm cargo bench …`).
///
/// # Errors
/// The name of no kernel.
pub fn set_kernel_by_name(name: &str) -> Result<(), String> {
    let k = match name {
        "matrixmultiply" | "mm" => DenseKernel::Matrixmultiply,
        "ovi" | "own" | "avx2" => DenseKernel::Avx2Fma6x16,
        n if n == DenseKernel::Avx2Fma6x16.name() => DenseKernel::Avx2Fma6x16,
        other => {
            return Err(format!(
                "unknown dense kernel {other:?}: expected matrixmultiply (mm) or ovi (own, avx2)"
            ))
        }
    };
    set_kernel(k);
    Ok(())
}

fn avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `C = A·B` (`accumulate == false`) or `C = C + A·B` on our AVX2 kernel, whichever
/// kernel [`kernel`] chose: for tests and benches that compare the two. Returns `false`,
/// having done nothing, where the kernel cannot run: no AVX2 and FMA, the `f64` build, an
/// empty product, or `C` without unit column stride.
///
/// # Panics
/// If the shapes do not agree.
pub fn own_kernel(
    a: &ndarray::ArrayRef2<Real>,
    b: &ndarray::ArrayRef2<Real>,
    accumulate: bool,
    c: &mut ndarray::ArrayRef2<Real>,
) -> bool {
    own_kernel_bias(a, b, accumulate, None, c)
}

/// [`own_kernel`] with a bias: `C = A·B + 1·biasᵀ` for a `bias` of `n` values (and
/// `accumulate == false`), the bits of `C`'s rows set to the bias and `C = C + A·B`.
///
/// # Panics
/// If the shapes do not agree, or a bias comes with `accumulate`.
pub fn own_kernel_bias(
    a: &ndarray::ArrayRef2<Real>,
    b: &ndarray::ArrayRef2<Real>,
    accumulate: bool,
    bias: Option<&[Real]>,
    c: &mut ndarray::ArrayRef2<Real>,
) -> bool {
    let ((m, k), n) = (a.dim(), b.ncols());
    assert_eq!((b.nrows(), c.dim()), (k, (m, n)), "own_kernel: shapes");
    assert!(
        bias.is_none_or(|b| b.len() == n && !accumulate),
        "own_kernel: bias"
    );
    let (sa, sb) = (a.strides(), b.strides());
    let (rsc, csc) = (c.strides()[0], c.strides()[1]);
    // `run_own` checks the CPU.
    run_own(
        (m, k, n),
        (a.as_ptr(), sa[0], sa[1]),
        (b.as_ptr(), sb[0], sb[1]),
        accumulate,
        bias.map(<[Real]>::as_ptr),
        (c.as_mut_ptr(), rsc, csc),
    )
}

/// [`own_kernel_bias`] for [`crate::flops`], where [`kernel`] chose it; `a`, `b`, `c`
/// are `m×k`, `k×n`, `m×n` matrices given by their first element and their (row, column)
/// strides in elements, with shapes already checked, and `bias` has `n` values.
pub(crate) fn try_own_kernel<T: 'static>(
    mkn: (usize, usize, usize),
    a: (*const T, isize, isize),
    b: (*const T, isize, isize),
    accumulate: bool,
    bias: Option<*const T>,
    c: (*mut T, isize, isize),
) -> bool {
    kernel() == DenseKernel::Avx2Fma6x16 && run_own(mkn, a, b, accumulate, bias, c)
}

#[allow(unused_variables)]
fn run_own<T: 'static>(
    (m, k, n): (usize, usize, usize),
    a: (*const T, isize, isize),
    b: (*const T, isize, isize),
    accumulate: bool,
    bias: Option<*const T>,
    c: (*mut T, isize, isize),
) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        if std::any::TypeId::of::<T>() != std::any::TypeId::of::<f32>()
            || m == 0
            || k == 0
            || n == 0
            || (c.2 != 1 && n != 1)
            || !avx2_fma()
        {
            return false;
        }
        // SAFETY: `T` is `f32`; the callers pass views of ndarray arrays with the stated
        // shapes (checked), `C` is borrowed mutably apart from `A` and `B` and has unit
        // column stride (or one column), and the CPU has AVX2 and FMA (checked).
        unsafe {
            crate::dense_avx2::sgemm(
                (m, k, n),
                (a.0.cast::<f32>(), a.1, a.2),
                (b.0.cast::<f32>(), b.1, b.2),
                accumulate,
                bias.map(<*const T>::cast::<f32>),
                (c.0.cast::<f32>(), c.1),
            );
        }
        true
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The arithmetic of every dense kernel, as plain loops: `C = A·B` (`accumulate == false`)
/// or `C = C + A·B`, each element summed from zero with one fused multiply-add per term,
/// over `k` ascending in blocks of [`KC`] whose sums are added into `C` with one rounding.
///
/// With FMA this is what matrixmultiply's FMA kernels and ours compute, bit for bit;
/// without FMA, matrixmultiply multiplies and adds separately (`fused == false` here).
/// Slow: for tests and for reading.
pub fn reference_gemm(
    a: &ndarray::ArrayRef2<Real>,
    b: &ndarray::ArrayRef2<Real>,
    accumulate: bool,
    c: &mut ndarray::ArrayRef2<Real>,
    fused: bool,
) {
    let ((m, k), n) = (a.dim(), b.ncols());
    assert_eq!((b.nrows(), c.dim()), (k, (m, n)), "reference_gemm: shapes");
    for i in 0..m {
        for j in 0..n {
            let mut out = c[[i, j]];
            let mut k0 = 0;
            while k0 < k {
                let k1 = (k0 + KC).min(k);
                let mut s: Real = 0.0;
                for l in k0..k1 {
                    s = if fused {
                        a[[i, l]].mul_add(b[[l, j]], s)
                    } else {
                        s + a[[i, l]] * b[[l, j]]
                    };
                }
                // matrixmultiply stores `α·s + β·C` with `β·C = +0` for `β = 0`: adding
                // `+0` turns an underflowed `-0` into `+0` and changes nothing else.
                out = if k0 == 0 && !accumulate {
                    s + 0.0
                } else {
                    out + s
                };
                k0 = k1;
            }
            c[[i, j]] = out;
        }
    }
}
