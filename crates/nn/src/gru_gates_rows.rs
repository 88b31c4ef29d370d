//! The row loops of [`crate::gru_gates`], forward and backward, compiled twice: once for
//! the baseline x86-64 target (128-bit SSE2 vectors) and once with AVX2 enabled (256-bit
//! vectors), chosen at run time from the CPU. Both copies are the same source
//! ([`forward_rows_plain`], [`backward_rows_plain`]): every element goes through the same
//! additions, multiplications and divisions in the same order, only more of them at a
//! time, and Rust never fuses a multiply and an add on its own, so the two give the same
//! bits (test below). Elsewhere than x86-64 the plain copy runs.

use ovi_tape::fastmath::{sigmoid, tanh};
use ovi_tape::Real;

/// Whether this CPU runs the AVX2 copies.
fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `$name(args)` runs `$plain(args)` compiled with AVX2 where the CPU has it (the copy
/// `$avx2`), else as the baseline build compiled it.
macro_rules! with_avx2_copy {
    ($(#[$doc:meta])* $name:ident, $avx2:ident, $plain:ident, ($($arg:ident: $ty:ty),* $(,)?)) => {
        $(#[$doc])*
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if avx2() {
                // SAFETY: only reached where the CPU has AVX2.
                return unsafe { $avx2($($arg),*) };
            }
            $plain($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $avx2($($arg: $ty),*) {
            $plain($($arg),*)
        }
    };
}

with_avx2_copy!(
    /// The gates and new state of every row: `gis`, `ghs` are `B × 3H` (blocks r, z, n),
    /// `hs` and `o` are `B × H`, `gt` receives r, z, n after their nonlinearities.
    forward_rows,
    forward_rows_avx2,
    forward_rows_plain,
    (gis: &[Real], ghs: &[Real], hs: &[Real], gt: &mut [Real], o: &mut [Real], hd: usize)
);

with_avx2_copy!(
    /// The pre-activation gradients `[da_r, da_z, da_n]` of every row into `da` (`B × 3H`,
    /// every entry written), from `G = ∂L/∂h'` (`gs`, `B × H`), the saved gates `gt`, the
    /// previous state `hs` and the n block of `gh` (`ghn`, `B × H`).
    backward_rows,
    backward_rows_avx2,
    backward_rows_plain,
    (da: &mut [Real], gs: &[Real], gt: &[Real], hs: &[Real], ghn: &[Real], hd: usize)
);

/// The forward rows as written (the reference of the AVX2 copy).
#[inline(always)]
pub(crate) fn forward_rows_plain(
    gis: &[Real],
    ghs: &[Real],
    hs: &[Real],
    gt: &mut [Real],
    o: &mut [Real],
    hd: usize,
) {
    // Row by row, with every block as its own exact-length slice so the inner loops have
    // no bounds checks and vectorise.
    for ((((a, c), g), hrow), orow) in gis
        .chunks_exact(3 * hd)
        .zip(ghs.chunks_exact(3 * hd))
        .zip(gt.chunks_exact_mut(3 * hd))
        .zip(hs.chunks_exact(hd))
        .zip(o.chunks_exact_mut(hd))
    {
        let (ar, a2) = a.split_at(hd);
        let (az, an) = a2.split_at(hd);
        let (cr, c2) = c.split_at(hd);
        let (cz, cn) = c2.split_at(hd);
        let (gr, g2) = g.split_at_mut(hd);
        let (gz, gn) = g2.split_at_mut(hd);
        let (ar, az, an, cr, cz, cn) = (
            &ar[..hd],
            &az[..hd],
            &an[..hd],
            &cr[..hd],
            &cz[..hd],
            &cn[..hd],
        );
        let (gr, gz, gn) = (&mut gr[..hd], &mut gz[..hd], &mut gn[..hd]);
        let (hrow, orow) = (&hrow[..hd], &mut orow[..hd]);
        // Simple passes, each a plain loop over one block.
        for j in 0..hd {
            gr[j] = ar[j] + cr[j];
            gz[j] = az[j] + cz[j];
        }
        gr.iter_mut().for_each(|v| *v = sigmoid(*v));
        gz.iter_mut().for_each(|v| *v = sigmoid(*v));
        for j in 0..hd {
            gn[j] = an[j] + gr[j] * cn[j];
        }
        gn.iter_mut().for_each(|v| *v = tanh(*v));
        for j in 0..hd {
            orow[j] = gn[j] + gz[j] * (hrow[j] - gn[j]);
        }
    }
}

/// The backward rows as written (the reference of the AVX2 copy).
#[inline(always)]
pub(crate) fn backward_rows_plain(
    da: &mut [Real],
    gs: &[Real],
    gt: &[Real],
    hs: &[Real],
    ghn: &[Real],
    hd: usize,
) {
    for ((((drow, grow), gtrow), hrow), ghrow) in da
        .chunks_exact_mut(3 * hd)
        .zip(gs.chunks_exact(hd))
        .zip(gt.chunks_exact(3 * hd))
        .zip(hs.chunks_exact(hd))
        .zip(ghn.chunks_exact(hd))
    {
        let (dr_out, d2) = drow.split_at_mut(hd);
        let (dz_out, dn_out) = d2.split_at_mut(hd);
        let (dr_out, dz_out, dn_out) = (&mut dr_out[..hd], &mut dz_out[..hd], &mut dn_out[..hd]);
        let (r, z, n) = (&gtrow[..hd], &gtrow[hd..2 * hd], &gtrow[2 * hd..3 * hd]);
        let (grow, hrow, ghn) = (&grow[..hd], &hrow[..hd], &ghrow[..hd]);
        for j in 0..hd {
            let gv = grow[j];
            let dn = gv * (1.0 - z[j]);
            let dz = gv * (hrow[j] - n[j]);
            let dan = dn * (1.0 - n[j] * n[j]);
            let dr = dan * ghn[j];
            dr_out[j] = dr * r[j] * (1.0 - r[j]);
            dz_out[j] = dz * z[j] * (1.0 - z[j]);
            dn_out[j] = dan;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Inputs spread over the gates' whole range, including saturation (|x| > 20) and the
    /// clamp of `exp` (|x| > 87), in an odd width so the vector loops have tails.
    fn inputs(len: usize, seed: u64) -> Vec<Real> {
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..len)
            .map(|k| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let u = (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                let scale = [4.0, 30.0, 200.0][k % 3];
                (u * scale) as Real
            })
            .collect()
    }

    /// The dispatched copy (AVX2 on a CPU that has it) gives the plain copy's bits.
    #[test]
    fn the_vector_copies_equal_the_plain_rows_bit_for_bit() {
        for (b, hd) in [(7, 13), (256, 64), (3, 1)] {
            let (gis, ghs, hs) = (
                inputs(b * 3 * hd, 1),
                inputs(b * 3 * hd, 2),
                inputs(b * hd, 3),
            );
            let (mut gt1, mut o1) = (vec![0.0; b * 3 * hd], vec![0.0; b * hd]);
            let (mut gt2, mut o2) = (gt1.clone(), o1.clone());
            forward_rows(&gis, &ghs, &hs, &mut gt1, &mut o1, hd);
            forward_rows_plain(&gis, &ghs, &hs, &mut gt2, &mut o2, hd);
            let bits = |v: &[Real]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&gt1), bits(&gt2), "gates, {b}×{hd}");
            assert_eq!(bits(&o1), bits(&o2), "h', {b}×{hd}");
            let g = inputs(b * hd, 4);
            let (mut d1, mut d2) = (vec![0.0; b * 3 * hd], vec![0.0; b * 3 * hd]);
            let ghn: Vec<Real> = ghs
                .chunks_exact(3 * hd)
                .flat_map(|row| &row[2 * hd..])
                .copied()
                .collect();
            backward_rows(&mut d1, &g, &gt1, &hs, &ghn, hd);
            backward_rows_plain(&mut d2, &g, &gt1, &hs, &ghn, hd);
            assert_eq!(bits(&d1), bits(&d2), "gradients, {b}×{hd}");
        }
        eprintln!("AVX2 copies ran: {}", avx2());
    }
}
