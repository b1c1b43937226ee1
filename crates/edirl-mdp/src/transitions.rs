//! The transition function `T(s' | s, a)` behind one interface, stored sparse or dense.
//!
//! Rows are indexed by `s * n_actions + a`. Sparse storage is compressed sparse rows (CSR): the successors of
//! a row and their probabilities are contiguous, so a Bellman backup touches only the non-zero entries.
//! Dense storage keeps all `S` probabilities of a row; its dot product is unrolled into eight independent
//! accumulators so that the compiler can vectorise it (floating-point sums are not reassociated otherwise).

use crate::error::{check_finite, MdpError};
use serde::{Deserialize, Serialize};

/// Tolerance on `|sum_s' T(s'|s,a) - 1|` used by [`Transitions::validate`] and the file loaders.
pub const PROB_TOLERANCE: f64 = 1e-6;

/// Fraction of non-zero entries above which [`Transitions::from_rows`] stores a transition function densely.
pub const DENSE_THRESHOLD: f64 = 0.25;

/// A transition function over `n_states` states and `n_actions` actions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Transitions {
    /// All `S * A * S` probabilities, row-major (`[(s * A + a) * S + s']`), and the same numbers ordered by
    /// successor (`by_next[(s * S + s') * A + a]`), so that value iteration forms all `A` backups of a state in
    /// one pass over its successors with one vector multiply-add each (no horizontal sums). Build with
    /// [`Transitions::dense`] or [`Transitions::from_rows`], which keep the two in step.
    Dense { n_states: usize, n_actions: usize, probs: Vec<f64>, by_next: Vec<f64> },
    /// Compressed sparse rows: row `r = s * A + a` owns `cols[row_ptr[r]..row_ptr[r + 1]]`.
    Sparse { n_states: usize, n_actions: usize, row_ptr: Vec<u32>, cols: Vec<u32>, probs: Vec<f64> },
}

/// One row `T(. | s, a)` of a transition function.
#[derive(Debug, Clone, Copy)]
pub enum Row<'a> {
    Dense(&'a [f64]),
    Sparse(&'a [u32], &'a [f64]),
}

impl Row<'_> {
    /// `sum_s' T(s'|s,a) v(s')`.
    #[inline]
    pub fn dot(&self, v: &[f64]) -> f64 {
        match *self {
            Row::Dense(p) => dense_dot(p, v),
            Row::Sparse(c, p) => sparse_dot(c, p, v),
        }
    }

    /// The non-zero entries `(s', probability)`, in successor order, without allocating (hot loops use this;
    /// [`Row::entries`] collects the same sequence).
    #[inline]
    pub fn iter(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        let (dense, sparse) = match *self {
            Row::Dense(p) => (Some(p.iter().enumerate().filter(|(_, &x)| x != 0.0).map(|(i, &x)| (i, x))), None),
            Row::Sparse(c, p) => (None, Some(c.iter().zip(p).map(|(&i, &x)| (i as usize, x)))),
        };
        dense.into_iter().flatten().chain(sparse.into_iter().flatten())
    }

    /// The non-zero entries `(s', probability)`.
    pub fn entries(&self) -> Vec<(usize, f64)> {
        match *self {
            Row::Dense(p) => p.iter().enumerate().filter(|(_, &x)| x != 0.0).map(|(i, &x)| (i, x)).collect(),
            Row::Sparse(c, p) => c.iter().zip(p).map(|(&i, &x)| (i as usize, x)).collect(),
        }
    }
}

/// Dot product with eight independent accumulators (vectorisable: two 4-lane vectors under AVX2).
#[inline(always)]
pub fn dense_dot(p: &[f64], v: &[f64]) -> f64 {
    debug_assert_eq!(p.len(), v.len());
    let n = p.len().min(v.len());
    let (p, v) = (&p[..n], &v[..n]);
    let mut acc = [0.0f64; 8];
    let pc = p.chunks_exact(8);
    let vc = v.chunks_exact(8);
    let (pr, vr) = (pc.remainder(), vc.remainder());
    for (a, b) in pc.zip(vc) {
        for k in 0..8 {
            acc[k] += a[k] * b[k];
        }
    }
    let mut tail = 0.0;
    for (a, b) in pr.iter().zip(vr) {
        tail += a * b;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

#[inline]
fn sparse_dot(c: &[u32], p: &[f64], v: &[f64]) -> f64 {
    let mut acc = 0.0;
    for (&j, &x) in c.iter().zip(p) {
        acc += x * v[j as usize];
    }
    acc
}

/// The successor-major copy of row-major dense probabilities.
fn by_next(ns: usize, na: usize, probs: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; probs.len()];
    for s in 0..ns {
        for a in 0..na {
            for j in 0..ns {
                out[(s * ns + j) * na + a] = probs[(s * na + a) * ns + j];
            }
        }
    }
    out
}

fn row_field(n_actions: usize, r: usize) -> String {
    format!("transitions[{}][{}]", r / n_actions, r % n_actions)
}

fn check_row(field: &str, n_states: usize, entries: &[(usize, f64)], tol: f64) -> Result<(), MdpError> {
    let mut sum = 0.0;
    for &(j, p) in entries {
        if j >= n_states {
            return Err(MdpError::StateOutOfRange { field: field.to_string(), state: j, n_states });
        }
        if !p.is_finite() {
            return Err(MdpError::NotFinite { field: format!("{field}[{j}]"), value: p });
        }
        if p < 0.0 {
            return Err(MdpError::Negative { field: format!("{field}[{j}]"), value: p });
        }
        sum += p;
    }
    if (sum - 1.0).abs() > tol {
        return Err(MdpError::RowSum { field: field.to_string(), sum, tol });
    }
    Ok(())
}

impl Transitions {
    /// A dense transition function from `S * A * S` probabilities (row-major), validated.
    pub fn dense(n_states: usize, n_actions: usize, probs: Vec<f64>) -> Result<Self, MdpError> {
        if n_states == 0 || n_actions == 0 {
            return Err(MdpError::Invalid {
                field: "transitions".into(),
                message: "an MDP needs at least one state and one action".into(),
            });
        }
        if probs.len() != n_states * n_actions * n_states {
            return Err(MdpError::Dimension {
                field: "transitions".into(),
                expected: format!("{} probabilities (S*A*S)", n_states * n_actions * n_states),
                found: probs.len().to_string(),
            });
        }
        let by_next = by_next(n_states, n_actions, &probs);
        let t = Transitions::Dense { n_states, n_actions, probs, by_next };
        t.validate(PROB_TOLERANCE)?;
        Ok(t)
    }

    /// A sparse transition function from rows `r = s * A + a` of `(s', probability)` pairs, validated.
    /// Duplicate successors are summed; explicit zeros are dropped.
    pub fn sparse(n_states: usize, n_actions: usize, rows: Vec<Vec<(usize, f64)>>) -> Result<Self, MdpError> {
        Self::check_rows(n_states, n_actions, &rows)?;
        let mut row_ptr = Vec::with_capacity(rows.len() + 1);
        let mut cols = Vec::new();
        let mut probs = Vec::new();
        row_ptr.push(0u32);
        for mut row in rows {
            row.sort_by_key(|e| e.0);
            let start = cols.len();
            for (j, p) in row {
                if p == 0.0 {
                    continue;
                }
                if cols.len() > start && *cols.last().unwrap() as usize == j {
                    *probs.last_mut().unwrap() += p;
                } else {
                    cols.push(j as u32);
                    probs.push(p);
                }
            }
            row_ptr.push(cols.len() as u32);
        }
        Ok(Transitions::Sparse { n_states, n_actions, row_ptr, cols, probs })
    }

    /// Build from rows, storing densely when more than [`DENSE_THRESHOLD`] of the entries are non-zero.
    pub fn from_rows(n_states: usize, n_actions: usize, rows: Vec<Vec<(usize, f64)>>) -> Result<Self, MdpError> {
        Self::check_rows(n_states, n_actions, &rows)?;
        let nnz: usize = rows.iter().map(|r| r.iter().filter(|e| e.1 != 0.0).count()).sum();
        let density = nnz as f64 / (n_states * n_actions * n_states) as f64;
        if density > DENSE_THRESHOLD {
            let mut probs = vec![0.0; n_states * n_actions * n_states];
            for (r, row) in rows.iter().enumerate() {
                for &(j, p) in row {
                    probs[r * n_states + j] += p;
                }
            }
            let by_next = by_next(n_states, n_actions, &probs);
            Ok(Transitions::Dense { n_states, n_actions, probs, by_next })
        } else {
            Self::sparse(n_states, n_actions, rows)
        }
    }

    fn check_rows(n_states: usize, n_actions: usize, rows: &[Vec<(usize, f64)>]) -> Result<(), MdpError> {
        if n_states == 0 || n_actions == 0 {
            return Err(MdpError::Invalid {
                field: "transitions".into(),
                message: "an MDP needs at least one state and one action".into(),
            });
        }
        if rows.len() != n_states * n_actions {
            return Err(MdpError::Dimension {
                field: "transitions".into(),
                expected: format!("{} rows (S*A)", n_states * n_actions),
                found: rows.len().to_string(),
            });
        }
        for (r, row) in rows.iter().enumerate() {
            check_row(&row_field(n_actions, r), n_states, row, PROB_TOLERANCE)?;
        }
        Ok(())
    }

    /// A deterministic transition function: `next[s * A + a]` is the successor of `(s, a)`.
    pub fn deterministic(n_states: usize, n_actions: usize, next: &[usize]) -> Result<Self, MdpError> {
        Self::sparse(n_states, n_actions, next.iter().map(|&j| vec![(j, 1.0)]).collect())
    }

    pub fn n_states(&self) -> usize {
        match self {
            Transitions::Dense { n_states, .. } | Transitions::Sparse { n_states, .. } => *n_states,
        }
    }

    pub fn n_actions(&self) -> usize {
        match self {
            Transitions::Dense { n_actions, .. } | Transitions::Sparse { n_actions, .. } => *n_actions,
        }
    }

    pub fn is_sparse(&self) -> bool {
        matches!(self, Transitions::Sparse { .. })
    }

    /// Whether every row has a single successor (as in mazes without slip).
    pub fn is_deterministic(&self) -> bool {
        match self {
            Transitions::Sparse { row_ptr, .. } => row_ptr.windows(2).all(|w| w[1] - w[0] == 1),
            Transitions::Dense { probs, n_states, .. } => {
                probs.chunks_exact(*n_states).all(|r| r.iter().filter(|&&p| p != 0.0).count() == 1)
            }
        }
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        match self {
            Transitions::Dense { probs, .. } => probs.len(),
            Transitions::Sparse { cols, .. } => cols.len(),
        }
    }

    /// The row `T(. | s, a)`. Panics if `s` or `a` is out of range (callers validate inputs first).
    #[inline]
    pub fn row(&self, s: usize, a: usize) -> Row<'_> {
        match self {
            Transitions::Dense { n_states, n_actions, probs, .. } => {
                let r = s * n_actions + a;
                Row::Dense(&probs[r * n_states..(r + 1) * n_states])
            }
            Transitions::Sparse { n_actions, row_ptr, cols, probs, .. } => {
                let r = s * n_actions + a;
                let (lo, hi) = (row_ptr[r] as usize, row_ptr[r + 1] as usize);
                Row::Sparse(&cols[lo..hi], &probs[lo..hi])
            }
        }
    }

    /// `sum_s' T(s'|s,a) v(s')`.
    #[inline]
    pub fn expect(&self, s: usize, a: usize, v: &[f64]) -> f64 {
        self.row(s, a).dot(v)
    }

    /// Sample a successor of `(s, a)` by inversion, given a uniform number `u` in `[0, 1)`.
    pub fn sample_next(&self, s: usize, a: usize, u: f64) -> usize {
        let mut acc = 0.0;
        let mut last = None;
        for (j, p) in self.row(s, a).iter() {
            acc += p;
            if u < acc {
                return j;
            }
            last = Some(j);
        }
        // Rounding: the row sums to 1 within tolerance; fall back on the last successor.
        last.unwrap_or(s)
    }

    /// All rows as `(s', probability)` lists, indexed by `s * A + a`.
    pub fn to_rows(&self) -> Vec<Vec<(usize, f64)>> {
        let (ns, na) = (self.n_states(), self.n_actions());
        (0..ns * na).map(|r| self.row(r / na, r % na).entries()).collect()
    }

    /// Validate every row: successors in range, probabilities finite, non-negative and summing to 1 within `tol`.
    pub fn validate(&self, tol: f64) -> Result<(), MdpError> {
        let (ns, na) = (self.n_states(), self.n_actions());
        if let Transitions::Dense { probs, .. } = self {
            check_finite("transitions", probs)?;
        }
        for s in 0..ns {
            for a in 0..na {
                check_row(&row_field(na, s * na + a), ns, &self.row(s, a).entries(), tol)?;
            }
        }
        Ok(())
    }

    /// Replace the rows of state `s` (one row per action), keeping the storage kind.
    /// Used to compose environments from state-individual transition choices.
    pub fn with_state_rows(&self, s: usize, rows: &[Vec<(usize, f64)>]) -> Transitions {
        let mut all = self.to_rows();
        let na = self.n_actions();
        for (a, row) in rows.iter().enumerate() {
            all[s * na + a] = row.clone();
        }
        let (ns, sparse) = (self.n_states(), self.is_sparse());
        if sparse {
            Transitions::sparse(ns, na, all).expect("rows were valid")
        } else {
            Transitions::from_rows(ns, na, all).expect("rows were valid")
        }
    }

    /// The states reachable from `starts` (with positive probability, in any number of steps, under any
    /// actions), the starts included, ascending: the smallest set closed under these transitions that holds
    /// them. Costs O(nnz) at most. Panics if a start is out of range (callers validate inputs first).
    pub fn reachable_from(&self, starts: impl IntoIterator<Item = usize>) -> Vec<usize> {
        let (ns, na) = (self.n_states(), self.n_actions());
        let mut seen = vec![false; ns];
        let mut stack: Vec<usize> = Vec::new();
        for s in starts {
            if !seen[s] {
                seen[s] = true;
                stack.push(s);
            }
        }
        while let Some(s) = stack.pop() {
            for a in 0..na {
                for (j, p) in self.row(s, a).iter() {
                    if p > 0.0 && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        (0..ns).filter(|&s| seen[s]).collect()
    }

    /// The largest absolute difference between two transition functions of the same shape, over all entries.
    pub fn max_abs_diff(&self, other: &Transitions) -> f64 {
        let (ns, na) = (self.n_states(), self.n_actions());
        let mut worst = 0.0f64;
        let mut buf = vec![0.0; ns];
        for s in 0..ns {
            for a in 0..na {
                buf.iter_mut().for_each(|x| *x = 0.0);
                for (j, p) in self.row(s, a).entries() {
                    buf[j] += p;
                }
                for (j, p) in other.row(s, a).entries() {
                    buf[j] -= p;
                }
                worst = buf.iter().fold(worst, |m, x| m.max(x.abs()));
            }
        }
        worst
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sparse_and_dense_agree() {
        let rows = vec![vec![(0, 0.5), (1, 0.5)], vec![(1, 1.0)], vec![(0, 1.0)], vec![(0, 0.25), (1, 0.75)]];
        let s = Transitions::sparse(2, 2, rows.clone()).unwrap();
        let mut probs = vec![0.0; 8];
        for (r, row) in rows.iter().enumerate() {
            for &(j, p) in row {
                probs[r * 2 + j] = p;
            }
        }
        let d = Transitions::dense(2, 2, probs).unwrap();
        let v = [1.0, 3.0];
        for st in 0..2 {
            for a in 0..2 {
                assert!((s.expect(st, a, &v) - d.expect(st, a, &v)).abs() < 1e-15);
            }
        }
        assert_eq!(s.expect(1, 1, &v), 0.25 + 2.25);
        assert_eq!(s.max_abs_diff(&d), 0.0);
    }

    #[test]
    fn rejects_bad_rows() {
        let e = Transitions::sparse(2, 1, vec![vec![(0, 0.5)], vec![(1, 1.0)]]).unwrap_err();
        assert!(matches!(e, MdpError::RowSum { .. }), "{e}");
        assert!(e.to_string().starts_with("transitions[0][0]"), "{e}");
        let e = Transitions::sparse(2, 1, vec![vec![(2, 1.0)], vec![(1, 1.0)]]).unwrap_err();
        assert!(matches!(e, MdpError::StateOutOfRange { .. }));
        let e = Transitions::sparse(2, 1, vec![vec![(0, 1.5), (1, -0.5)], vec![(1, 1.0)]]).unwrap_err();
        assert!(matches!(e, MdpError::Negative { .. }));
        let e = Transitions::dense(1, 1, vec![f64::NAN]).unwrap_err();
        assert!(matches!(e, MdpError::NotFinite { .. }));
        let e = Transitions::dense(2, 1, vec![1.0]).unwrap_err();
        assert!(matches!(e, MdpError::Dimension { .. }));
    }

    #[test]
    fn from_rows_picks_storage() {
        let det = Transitions::from_rows(4, 1, (0..4).map(|s| vec![((s + 1) % 4, 1.0)]).collect()).unwrap();
        assert!(det.is_sparse());
        let full = Transitions::from_rows(2, 1, vec![vec![(0, 0.5), (1, 0.5)], vec![(0, 0.5), (1, 0.5)]]).unwrap();
        assert!(!full.is_sparse());
    }

    #[test]
    fn dense_dot_handles_tails() {
        for n in 0..11 {
            let p: Vec<f64> = (0..n).map(|i| i as f64).collect();
            let v: Vec<f64> = (0..n).map(|i| 1.0 + i as f64).collect();
            let naive: f64 = p.iter().zip(&v).map(|(a, b)| a * b).sum();
            assert!((dense_dot(&p, &v) - naive).abs() < 1e-12);
        }
    }
}
