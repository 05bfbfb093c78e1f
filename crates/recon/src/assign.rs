//! Optimal assignment (Hungarian algorithm, shortest augmenting paths with potentials).

/// Minimum-cost assignment of rows to columns of a `rows × cols` cost matrix (row-major).
/// Pairs whose cost is not below `forbidden` are never returned (gating).
/// Returns `(row, col)` pairs; each row and column at most once. O(n²·m).
pub fn assign(cost: &[f64], rows: usize, cols: usize, forbidden: f64) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    Assigner::default().solve(cost, rows, cols, forbidden, &mut out);
    out
}

/// [`assign`] with its working memory kept from one problem to the next: a studio frame
/// solves hundreds of small gated groups, and allocating for each cost more than solving it.
#[derive(Clone, Debug, Default)]
pub struct Assigner {
    u: Vec<f64>,
    v: Vec<f64>,
    p: Vec<usize>,
    way: Vec<usize>,
    minv: Vec<f64>,
    used: Vec<bool>,
}

impl Assigner {
    /// [`assign`], its pairs appended to `out`.
    pub fn solve(&mut self, cost: &[f64], rows: usize, cols: usize, forbidden: f64, out: &mut Vec<(usize, usize)>) {
        if rows == 0 || cols == 0 || cost.len() != rows * cols {
            return;
        }
        // The algorithm wants rows ≤ cols: transpose if needed.
        let transposed = rows > cols;
        let (n, m) = if transposed { (cols, rows) } else { (rows, cols) };
        // Larger than any sum of allowed costs, so that the most allowed pairs win first.
        let largest_allowed = cost.iter().copied().filter(|c| c.is_finite() && *c < forbidden).fold(1.0, f64::max);
        let big = largest_allowed * (n as f64 + 1.0) * 2.0 + 1.0;
        let at = |i: usize, j: usize| {
            let c = if transposed { cost[j * cols + i] } else { cost[i * cols + j] };
            if c.is_finite() && c < forbidden { c } else { big }
        };
        let allowed = |(r, c): (usize, usize)| cost[r * cols + c].is_finite() && cost[r * cols + c] < forbidden;
        if n == 1 {
            // One row (most gated groups): its cheapest column, the first of equals, as the
            // augmenting path below would choose.
            let (mut best, mut best_cost) = (0, at(0, 0));
            for j in 1..m {
                if at(0, j) < best_cost {
                    (best, best_cost) = (j, at(0, j));
                }
            }
            let pair = if transposed { (best, 0) } else { (0, best) };
            if allowed(pair) {
                out.push(pair);
            }
            return;
        }
        // 1-based potentials and matching as in the classic formulation.
        let Assigner { u, v, p, way, minv, used } = self;
        for (buffer, len, value) in [(&mut *u, n + 1, 0.0), (&mut *v, m + 1, 0.0), (&mut *minv, m + 1, f64::INFINITY)] {
            buffer.clear();
            buffer.resize(len, value);
        }
        for buffer in [&mut *p, &mut *way] {
            buffer.clear();
            buffer.resize(m + 1, 0);
        }
        used.clear();
        used.resize(m + 1, false);
        for i in 1..=n {
            p[0] = i;
            let mut j0 = 0;
            minv.fill(f64::INFINITY);
            used.fill(false);
            loop {
                used[j0] = true;
                let i0 = p[j0];
                let mut delta = f64::INFINITY;
                let mut j1 = 0;
                for j in 1..=m {
                    if !used[j] {
                        let cur = at(i0 - 1, j - 1) - u[i0] - v[j];
                        if cur < minv[j] {
                            minv[j] = cur;
                            way[j] = j0;
                        }
                        if minv[j] < delta {
                            delta = minv[j];
                            j1 = j;
                        }
                    }
                }
                for j in 0..=m {
                    if used[j] {
                        u[p[j]] += delta;
                        v[j] -= delta;
                    } else {
                        minv[j] -= delta;
                    }
                }
                j0 = j1;
                if p[j0] == 0 {
                    break;
                }
            }
            loop {
                let j1 = way[j0];
                p[j0] = p[j1];
                j0 = j1;
                if j0 == 0 {
                    break;
                }
            }
        }
        out.extend(
            (1..=m)
                .filter(|&j| p[j] != 0)
                .map(|j| if transposed { (j - 1, p[j] - 1) } else { (p[j] - 1, j - 1) })
                .filter(|&pair| allowed(pair)),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::assign;

    /// Brute force over all injective maps of the smaller side.
    fn brute(cost: &[f64], rows: usize, cols: usize, forbidden: f64) -> f64 {
        fn go(r: usize, rows: usize, cols: usize, cost: &[f64], forbidden: f64, taken: &mut Vec<bool>) -> (usize, f64) {
            if r == rows {
                return (0, 0.0);
            }
            let mut best = go(r + 1, rows, cols, cost, forbidden, taken);
            for c in 0..cols {
                let x = cost[r * cols + c];
                if !taken[c] && x < forbidden {
                    taken[c] = true;
                    let (n, s) = go(r + 1, rows, cols, cost, forbidden, taken);
                    taken[c] = false;
                    let cand = (n + 1, s + x);
                    if cand.0 > best.0 || (cand.0 == best.0 && cand.1 < best.1) {
                        best = cand;
                    }
                }
            }
            best
        }
        go(0, rows, cols, cost, forbidden, &mut vec![false; cols]).1
    }

    #[test]
    fn matches_brute_force() {
        let mut seed = 1u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..300 {
            let rows = 1 + (rnd() * 5.0) as usize;
            let cols = 1 + (rnd() * 5.0) as usize;
            let cost: Vec<f64> = (0..rows * cols).map(|_| rnd()).collect();
            let got = assign(&cost, rows, cols, 2.0);
            assert_eq!(got.len(), rows.min(cols));
            let total: f64 = got.iter().map(|&(r, c)| cost[r * cols + c]).sum();
            assert!((total - brute(&cost, rows, cols, 2.0)).abs() < 1e-9);
        }
        // An infinite bound still terminates (only infinite costs are forbidden then).
        assert_eq!(assign(&[0.1, f64::INFINITY, 0.3, 0.2], 2, 2, f64::INFINITY).len(), 2);
        // Gating: a forbidden pair is never returned.
        let got = assign(&[0.1, 5.0, 5.0, 5.0], 2, 2, 1.0);
        assert_eq!(got, vec![(0, 0)]);
    }
}
