//! The Pareto front of (events, tracking error): fewer messages against better tracking.

/// Indices of the points no other point dominates, when both coordinates are to be
/// minimised. A point dominates another when it is no worse in both and better in one.
/// Points with a NaN coordinate are never on the front.
pub fn front(points: &[(f64, f64)]) -> Vec<usize> {
    let mut order: Vec<usize> =
        (0..points.len()).filter(|&i| points[i].0.is_finite() && points[i].1.is_finite()).collect();
    order.sort_by(|&a, &b| points[a].0.total_cmp(&points[b].0).then(points[a].1.total_cmp(&points[b].1)));
    let mut out = Vec::new();
    let mut best_y = f64::INFINITY;
    let mut i = 0;
    while i < order.len() {
        // Points with equal x: only the lowest y of the group can be on the front, and
        // only if it beats everything with smaller x.
        let x = points[order[i]].0;
        let y = points[order[i]].1;
        if y < best_y {
            out.push(order[i]);
            // Exact duplicates of a front point are on the front too.
            let mut j = i + 1;
            while j < order.len() && points[order[j]] == (x, y) {
                out.push(order[j]);
                j += 1;
            }
            best_y = y;
        }
        while i < order.len() && points[order[i]].0 == x {
            i += 1;
        }
    }
    out.sort_unstable();
    out
}

/// Whether `a` dominates `b` (both minimised).
pub fn dominates(a: (f64, f64), b: (f64, f64)) -> bool {
    a.0 <= b.0 && a.1 <= b.1 && (a.0 < b.0 || a.1 < b.1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn front_of_a_small_set() {
        let pts = [(10.0, 5.0), (20.0, 3.0), (15.0, 6.0), (30.0, 3.0), (5.0, 9.0), (20.0, 2.5), (f64::NAN, 0.0)];
        // (15, 6) is dominated by (10, 5); (30, 3) and (20, 3) by (20, 2.5).
        assert_eq!(front(&pts), vec![0, 4, 5]);
    }

    #[test]
    fn front_is_non_dominated_and_complete() {
        // A deterministic pseudo-random cloud.
        let mut x = 12345u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x % 1000) as f64
        };
        let pts: Vec<(f64, f64)> = (0..300).map(|_| (next(), next())).collect();
        let f = front(&pts);
        assert!(!f.is_empty());
        for &i in &f {
            assert!(pts.iter().all(|&p| !dominates(p, pts[i])), "front point {i} is dominated");
        }
        for i in 0..pts.len() {
            if !f.contains(&i) {
                assert!(pts.iter().any(|&p| dominates(p, pts[i])), "point {i} is off the front but not dominated");
            }
        }
    }
}
