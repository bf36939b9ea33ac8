//! Descriptor matching between two sets of RootSIFT descriptors: Lowe's ratio test and the
//! mutual check over the full distance matrix, one f32 matrix product (faer's GEMM: for unit
//! vectors `|a - b|² = |a|² + |b|² - 2 a·b`). The query's matching against its candidates
//! and the index's matching between neighbouring database images both use it.
//!
//! Exhaustive rather than approximate (FLANN, an inverted file): a set is at most a few
//! thousand descriptors, where the product runs at the core's full width and finds the true
//! nearest and second-nearest neighbours the ratio test needs.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use super::features::{DESCRIPTOR_LEN, DESCRIPTOR_SCALE};

/// One match: row `a` of the first set, row `b` of the second, their squared distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DescriptorMatch {
    /// Row in the first set.
    pub a: usize,
    /// Row in the second set.
    pub b: usize,
    /// Squared descriptor distance (unit vectors: 0..4).
    pub distance2: f32,
}

/// A descriptor set as f32 rows with their squared norms.
#[derive(Debug, Clone, Default)]
pub struct DescriptorSet {
    rows: Vec<f32>,
    norms2: Vec<f32>,
}

impl DescriptorSet {
    /// The set of `bytes` (RootSIFT at [`DESCRIPTOR_SCALE`], [`DESCRIPTOR_LEN`] a row),
    /// reusing this set's buffers.
    pub fn fill(&mut self, bytes: &[u8]) {
        self.rows.clear();
        self.rows
            .extend(bytes.iter().map(|&b| f32::from(b) / DESCRIPTOR_SCALE));
        self.norms2.clear();
        self.norms2.extend(
            self.rows
                .chunks_exact(DESCRIPTOR_LEN)
                .map(|r| r.iter().map(|v| v * v).sum::<f32>()),
        );
    }

    /// The set of `bytes`.
    pub fn new(bytes: &[u8]) -> DescriptorSet {
        let mut s = DescriptorSet::default();
        s.fill(bytes);
        s
    }

    /// Descriptors held.
    pub fn len(&self) -> usize {
        self.norms2.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.norms2.is_empty()
    }
}

/// The matches from `a` to `b` whose nearest neighbour is nearer than `ratio` times the
/// second-nearest (distances, not squared), and, with `mutual`, whose `b` has that `a` as its
/// own nearest. `dots` is scratch space reused between calls.
pub fn ratio_matches(
    a: &DescriptorSet,
    b: &DescriptorSet,
    ratio: f32,
    mutual: bool,
    dots: &mut Vec<f32>,
) -> Vec<DescriptorMatch> {
    let (n, m) = (a.len(), b.len());
    if n == 0 || m < 2 {
        return Vec::new();
    }
    dots.resize(m * n, 0.0);
    // dots (m x n, column-major: column i holds a's row i against every row of b).
    let lhs = MatRef::from_row_major_slice(&b.rows[..], m, DESCRIPTOR_LEN);
    let rhs = MatRef::from_row_major_slice(&a.rows[..], n, DESCRIPTOR_LEN).transpose();
    let dst = MatMut::from_column_major_slice_mut(&mut dots[..], m, n);
    matmul(dst, Accum::Replace, lhs, rhs, 1.0f32, Par::Seq);
    let ratio2 = ratio * ratio;
    // Best row of a per row of b, for the mutual check.
    let mut col_best = vec![(f32::MAX, usize::MAX); m];
    let mut row_best = Vec::with_capacity(n);
    for (i, &an) in a.norms2.iter().enumerate() {
        let column = &dots[i * m..(i + 1) * m];
        let (mut d1, mut d2, mut j1) = (f32::MAX, f32::MAX, usize::MAX);
        for (j, (&dot, &bn)) in column.iter().zip(&b.norms2).enumerate() {
            let d = an + bn - 2.0 * dot;
            if d < d1 {
                d2 = d1;
                d1 = d;
                j1 = j;
            } else if d < d2 {
                d2 = d;
            }
            if d < col_best[j].0 {
                col_best[j] = (d, i);
            }
        }
        row_best.push((d1, d2, j1));
    }
    row_best
        .into_iter()
        .enumerate()
        .filter(|&(i, (d1, d2, j1))| {
            j1 != usize::MAX
                && d1.max(0.0) < ratio2 * d2.max(0.0)
                && (!mutual || col_best[j1].1 == i)
        })
        .map(|(i, (d1, _, j1))| DescriptorMatch {
            a: i,
            b: j1,
            distance2: d1.max(0.0),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit descriptor at the byte scale, peaked at `k` (and a little at `k + 1`).
    fn peaked(k: usize, second: f32) -> Vec<u8> {
        bumped(k, k + 1, second)
    }

    /// A unit descriptor at the byte scale, peaked at `k` and `second` high at `j`.
    fn bumped(k: usize, j: usize, second: f32) -> Vec<u8> {
        let mut v = vec![0.0f32; DESCRIPTOR_LEN];
        v[k] = 1.0;
        v[j % DESCRIPTOR_LEN] = second;
        let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        v.iter()
            .map(|x| (x / norm * DESCRIPTOR_SCALE).round() as u8)
            .collect()
    }

    #[test]
    fn distinct_descriptors_match_their_twins_and_ambiguous_ones_do_not() {
        let a: Vec<u8> = [peaked(0, 0.0), peaked(10, 0.0), peaked(20, 0.0)].concat();
        // b: twins of a's first two (slightly perturbed), and two candidates equally near
        // a's third (the ratio test must refuse it).
        let b: Vec<u8> = [
            peaked(10, 0.05),
            peaked(0, 0.05),
            bumped(20, 21, 0.1),
            bumped(20, 22, 0.1),
        ]
        .concat();
        let (sa, sb) = (DescriptorSet::new(&a), DescriptorSet::new(&b));
        let matches = ratio_matches(&sa, &sb, 0.8, true, &mut Vec::new());
        let pairs: Vec<(usize, usize)> = matches.iter().map(|m| (m.a, m.b)).collect();
        assert_eq!(pairs, vec![(0, 1), (1, 0)]);
        assert!(matches.iter().all(|m| m.distance2 < 0.01));
    }

    #[test]
    fn the_mutual_check_refuses_a_one_sided_nearest() {
        // a0 and a1 both nearest b0; only the nearer of them is mutual.
        let a: Vec<u8> = [peaked(0, 0.0), peaked(0, 0.3)].concat();
        let b: Vec<u8> = [peaked(0, 0.01), peaked(64, 0.0)].concat();
        let (sa, sb) = (DescriptorSet::new(&a), DescriptorSet::new(&b));
        let mutual = ratio_matches(&sa, &sb, 0.9, true, &mut Vec::new());
        assert_eq!(mutual.iter().map(|m| m.a).collect::<Vec<_>>(), vec![0]);
        let one_sided = ratio_matches(&sa, &sb, 0.9, false, &mut Vec::new());
        assert_eq!(one_sided.len(), 2);
    }
}
