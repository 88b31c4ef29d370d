//! Clipping curves to a panel's y range. Plotters moves a point outside the chart onto
//! its edge, which bends the line through it; these cut a line where it leaves the range
//! instead, and a band to the part of it inside.

/// The pieces of the polyline `points` that lie within `lo ≤ y ≤ hi`, each segment cut
/// where it crosses a bound. A segment with a non-finite end is left out.
pub fn polyline(points: &[(f64, f64)], lo: f64, hi: f64) -> Vec<Vec<(f64, f64)>> {
    let mut pieces: Vec<Vec<(f64, f64)>> = Vec::new();
    for w in points.windows(2) {
        if !(w[0].1.is_finite() && w[1].1.is_finite()) {
            continue;
        }
        let Some((a, b)) = segment(w[0], w[1], lo, hi) else {
            continue;
        };
        match pieces.last_mut() {
            // The segment starts inside, where the last piece ended: one line goes on.
            Some(piece) if a == w[0] && piece.last() == Some(&a) => piece.push(b),
            _ => pieces.push(vec![a, b]),
        }
    }
    pieces
}

/// The part of the segment `p → q` within `lo ≤ y ≤ hi`, if any.
fn segment(p: (f64, f64), q: (f64, f64), lo: f64, hi: f64) -> Option<((f64, f64), (f64, f64))> {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let dy = q.1 - p.1;
    if dy == 0.0 {
        if p.1 < lo || p.1 > hi {
            return None;
        }
    } else {
        let (a, b) = ((lo - p.1) / dy, (hi - p.1) / dy);
        let (enter, leave) = if a < b { (a, b) } else { (b, a) };
        t0 = t0.max(enter);
        t1 = t1.min(leave);
        if t0 > t1 {
            return None;
        }
    }
    let at = |t: f64| {
        if t == 0.0 {
            p
        } else if t == 1.0 {
            q
        } else {
            (p.0 + t * (q.0 - p.0), (p.1 + t * dy).clamp(lo, hi))
        }
    };
    Some((at(t0), at(t1)))
}

/// The polygon `points` cut to the slab `lo ≤ y ≤ hi` (Sutherland–Hodgman against each
/// bound; the slab is convex, so this is exact, up to edges of zero area along a bound).
pub fn polygon(points: &[(f64, f64)], lo: f64, hi: f64) -> Vec<(f64, f64)> {
    let above_floor = half_plane(points, |y| y >= lo, lo);
    half_plane(&above_floor, |y| y <= hi, hi)
}

/// One Sutherland–Hodgman pass: the part of the closed polygon `points` where `keep(y)`,
/// whose boundary is the line `y = bound`.
fn half_plane(points: &[(f64, f64)], keep: impl Fn(f64) -> bool, bound: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(points.len() + 2);
    for (k, &q) in points.iter().enumerate() {
        let p = points[(k + points.len() - 1) % points.len()];
        let cross = || {
            let t = (bound - p.1) / (q.1 - p.1);
            (p.0 + t * (q.0 - p.0), bound)
        };
        match (keep(p.1), keep(q.1)) {
            (true, true) => out.push(q),
            (true, false) => out.push(cross()),
            (false, true) => {
                out.push(cross());
                out.push(q);
            }
            (false, false) => {}
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_inside_the_range_is_kept_whole() {
        let line = [(0.0, 1.0), (1.0, 2.0), (2.0, 0.5)];
        assert_eq!(polyline(&line, 0.0, 3.0), vec![line.to_vec()]);
    }

    #[test]
    fn a_dip_below_the_floor_cuts_the_line_at_the_crossings() {
        // 0 → −100 → 0 with the floor at −10: the line leaves at x = 0.1 and comes back
        // at x = 1.9, and the two pieces keep the points inside.
        let line = [(0.0, 0.0), (1.0, -100.0), (2.0, 0.0), (3.0, 5.0)];
        let got = polyline(&line, -10.0, 40.0);
        assert_eq!(got.len(), 2, "{got:?}");
        assert_eq!(got[0][0], (0.0, 0.0));
        assert!((got[0][1].0 - 0.1).abs() < 1e-12 && got[0][1].1 == -10.0);
        assert!((got[1][0].0 - 1.9).abs() < 1e-12 && got[1][0].1 == -10.0);
        assert_eq!(&got[1][1..], &[(2.0, 0.0), (3.0, 5.0)]);
    }

    #[test]
    fn a_nan_test_breaks_the_line_instead_of_bending_it() {
        let line = [
            (0.0, 1.0),
            (1.0, 2.0),
            (2.0, f64::NAN),
            (3.0, 3.0),
            (4.0, 4.0),
        ];
        let got = polyline(&line, 0.0, 10.0);
        assert_eq!(got, vec![line[..2].to_vec(), line[3..].to_vec()]);
    }

    #[test]
    fn a_line_wholly_outside_is_dropped_and_a_jump_across_is_kept_inside() {
        assert!(polyline(&[(0.0, -50.0), (1.0, -40.0)], -10.0, 40.0).is_empty());
        // From below the floor to above the ceiling in one segment: only the middle.
        let got = polyline(&[(0.0, -60.0), (1.0, 90.0)], -10.0, 40.0);
        assert_eq!(got.len(), 1);
        assert!((got[0][0].0 - 1.0 / 3.0).abs() < 1e-12 && got[0][0].1 == -10.0);
        assert!((got[0][1].0 - 2.0 / 3.0).abs() < 1e-12 && got[0][1].1 == 40.0);
    }

    fn area(p: &[(f64, f64)]) -> f64 {
        (0..p.len())
            .map(|k| {
                let (a, b) = (p[k], p[(k + 1) % p.len()]);
                a.0 * b.1 - b.0 * a.1
            })
            .sum::<f64>()
            .abs()
            / 2.0
    }

    #[test]
    fn a_band_is_cut_to_the_part_inside_the_slab() {
        // A 2 × 100 rectangle from y = −90 to 10, cut to y ≥ −10: 2 × 20 remains.
        let band = [(0.0, 10.0), (2.0, 10.0), (2.0, -90.0), (0.0, -90.0)];
        let cut = polygon(&band, -10.0, 40.0);
        assert!((area(&cut) - 40.0).abs() < 1e-9, "{cut:?}");
        assert!(cut.iter().all(|p| (-10.0..=40.0).contains(&p.1)));
        // Wholly inside: unchanged.
        assert!((area(&polygon(&band, -100.0, 100.0)) - 200.0).abs() < 1e-9);
    }
}
