//! Retrieval: the database images whose VLAD vectors are nearest a query's (largest dot
//! product of the unit vectors), the candidates the matching stage verifies.

use super::index::LocalizationIndex;

/// A database image retrieved for a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Retrieved {
    /// Index into the localization index's images.
    pub image: u32,
    /// Dot product of the two VLAD vectors (1 = identical).
    pub score: f32,
}

/// The `k` images of `index` whose VLAD vectors are nearest `vlad`, best first.
pub fn retrieve(index: &LocalizationIndex, vlad: &[f32], k: usize) -> Vec<Retrieved> {
    top_k(index.vlad_all(), vlad, k)
}

/// The `k` rows of `database` (row after row, `query.len()` floats each) with the largest
/// dot product with `query`, best first.
pub fn top_k(database: &[f32], query: &[f32], k: usize) -> Vec<Retrieved> {
    let d = query.len();
    if d == 0 || k == 0 {
        return Vec::new();
    }
    let mut scored: Vec<Retrieved> = database
        .chunks_exact(d)
        .enumerate()
        .map(|(i, row)| Retrieved {
            image: i as u32,
            score: row.iter().zip(query).map(|(a, b)| a * b).sum(),
        })
        .collect();
    let k = k.min(scored.len());
    if k == 0 {
        return scored;
    }
    scored.select_nth_unstable_by(k - 1, |a, b| b.score.total_cmp(&a.score));
    scored.truncate(k);
    scored.sort_by(|a, b| b.score.total_cmp(&a.score));
    scored
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_rows_come_first() {
        let db = [1.0, 0.0, 0.0, 1.0, 0.6, 0.8, -1.0, 0.0];
        let got = top_k(&db, &[0.8, 0.6], 2);
        assert_eq!(got.iter().map(|r| r.image).collect::<Vec<_>>(), vec![2, 0]);
        assert!((got[0].score - 0.96).abs() < 1e-6);
        assert_eq!(top_k(&db, &[0.8, 0.6], 10).len(), 4);
        assert!(top_k(&db, &[], 3).is_empty());
    }
}
