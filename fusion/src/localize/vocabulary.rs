//! The global descriptor of an image for retrieval: VLAD (Jégou et al., "Aggregating local
//! descriptors into a compact image representation", 2010) over a k-means vocabulary of the
//! run's own RootSIFT descriptors.
//!
//! Each descriptor is assigned to its nearest visual word; per word, the residuals
//! (descriptor minus word) are summed; each word's block is L2-normalised on its own
//! ("intra-normalisation", Arandjelović and Zisserman, "All about VLAD", 2013: a burst of
//! similar descriptors, the repeated bricks or ceiling tiles of a corridor, no longer
//! dominates), then the whole vector is power-normalised (signed square root) and
//! L2-normalised. Two images are compared by the dot product of their vectors.
//!
//! The vocabulary is trained on the database itself (OpenCV's k-means with k-means++
//! seeding on a sample of the indexed images' descriptors): the building's own appearance
//! decides the words, and nothing is downloaded.

use opencv::core::{Mat, TermCriteria, TermCriteria_Type, Vector, CV_32F};
use opencv::prelude::*;

use super::features::{cv, DESCRIPTOR_LEN, DESCRIPTOR_SCALE};
use super::LocalizeError;

/// A vocabulary of visual words.
#[derive(Debug, Clone, PartialEq)]
pub struct Vocabulary {
    /// `k * DESCRIPTOR_LEN` floats, word after word, in the descriptors' float scale (a byte
    /// divided by [`DESCRIPTOR_SCALE`]).
    pub words: Vec<f32>,
}

/// k-means settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VocabularyOptions {
    /// Visual words.
    pub words: usize,
    /// Descriptors the vocabulary is trained on at most (sampled evenly).
    pub max_training: usize,
    /// Lloyd iterations at most.
    pub iterations: u32,
}

impl Default for VocabularyOptions {
    fn default() -> Self {
        VocabularyOptions {
            // Measured on 40 phone queries of the thesis-size run (1,820 indexed images):
            // 64 words localize 22 (the right place rarely topped the shortlist), 128 words
            // 24, 256 words 29; on a 30 s run (155 images) 27, 29, 30. The VLAD file grows
            // with the words: 131 KB per image at 256.
            words: 256,
            max_training: 60_000,
            iterations: 15,
        }
    }
}

impl Vocabulary {
    /// Words in the vocabulary.
    pub fn len(&self) -> usize {
        self.words.len() / DESCRIPTOR_LEN
    }

    /// True without words.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// Length of the VLAD vectors of this vocabulary.
    pub fn vlad_len(&self) -> usize {
        self.words.len()
    }

    /// Trains `options.words` words on `descriptors` (bytes, `DESCRIPTOR_LEN` each); the
    /// sample is every n-th descriptor, so that every image contributes.
    pub fn train(
        descriptors: &[u8],
        options: &VocabularyOptions,
    ) -> Result<Vocabulary, LocalizeError> {
        let n = descriptors.len() / DESCRIPTOR_LEN;
        if n < options.words.max(1) {
            return Err(LocalizeError::Image(format!(
                "{n} descriptors are too few to train {} visual words",
                options.words
            )));
        }
        let step = n.div_ceil(options.max_training.max(options.words));
        let sample: Vec<usize> = (0..n).step_by(step.max(1)).collect();
        let mut data = Mat::new_rows_cols_with_default(
            sample.len() as i32,
            DESCRIPTOR_LEN as i32,
            CV_32F,
            0.0.into(),
        )
        .map_err(cv("Mat::new"))?;
        {
            let out = data
                .data_typed_mut::<f32>()
                .map_err(cv("Mat::data_typed_mut"))?;
            for (row, &i) in sample.iter().enumerate() {
                let d = &descriptors[i * DESCRIPTOR_LEN..(i + 1) * DESCRIPTOR_LEN];
                for (o, &b) in out[row * DESCRIPTOR_LEN..(row + 1) * DESCRIPTOR_LEN]
                    .iter_mut()
                    .zip(d)
                {
                    *o = f32::from(b) / DESCRIPTOR_SCALE;
                }
            }
        }
        let mut labels = Vector::<i32>::new();
        let mut centers = Mat::default();
        let criteria = TermCriteria::new(
            TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
            options.iterations as i32,
            1e-4,
        )
        .map_err(cv("TermCriteria::new"))?;
        opencv::core::set_rng_seed(0x7275_7468).map_err(cv("setRNGSeed"))?;
        opencv::core::kmeans(
            &data,
            options.words as i32,
            &mut labels,
            criteria,
            1,
            opencv::core::KMEANS_PP_CENTERS,
            &mut centers,
        )
        .map_err(cv("kmeans"))?;
        let words = centers
            .data_typed::<f32>()
            .map_err(cv("Mat::data_typed"))?
            .to_vec();
        if words.len() != options.words * DESCRIPTOR_LEN {
            return Err(LocalizeError::Image(format!(
                "k-means returned {} values for {} words",
                words.len(),
                options.words
            )));
        }
        Ok(Vocabulary { words })
    }

    /// The word nearest `d` (floats).
    fn nearest(&self, d: &[f32; DESCRIPTOR_LEN]) -> usize {
        let mut best = (f32::MAX, 0);
        for (w, word) in self.words.chunks_exact(DESCRIPTOR_LEN).enumerate() {
            let dist: f32 = word.iter().zip(d).map(|(a, b)| (a - b) * (a - b)).sum();
            if dist < best.0 {
                best = (dist, w);
            }
        }
        best.1
    }

    /// The VLAD vector of an image's descriptors (bytes, `DESCRIPTOR_LEN` each), unit length
    /// (all zero without descriptors).
    pub fn vlad(&self, descriptors: &[u8]) -> Vec<f32> {
        let mut v = vec![0.0f32; self.vlad_len()];
        let mut d = [0.0f32; DESCRIPTOR_LEN];
        for bytes in descriptors.chunks_exact(DESCRIPTOR_LEN) {
            for (o, &b) in d.iter_mut().zip(bytes) {
                *o = f32::from(b) / DESCRIPTOR_SCALE;
            }
            let w = self.nearest(&d);
            let word = &self.words[w * DESCRIPTOR_LEN..(w + 1) * DESCRIPTOR_LEN];
            for ((o, a), c) in v[w * DESCRIPTOR_LEN..(w + 1) * DESCRIPTOR_LEN]
                .iter_mut()
                .zip(&d)
                .zip(word)
            {
                *o += a - c;
            }
        }
        for block in v.chunks_exact_mut(DESCRIPTOR_LEN) {
            normalize(block);
        }
        for x in v.iter_mut() {
            *x = x.signum() * x.abs().sqrt();
        }
        normalize(&mut v);
        v
    }
}

/// Scales `v` to unit length (leaves a zero vector alone).
fn normalize(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 0.0 {
        v.iter_mut().for_each(|x| *x /= n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Descriptors of "objects" `objects` (pseudo-random fixed byte vectors), each seen
    /// `per` times with a small deterministic jitter.
    fn scene(objects: std::ops::Range<u64>, per: u64) -> Vec<u8> {
        let mut out = Vec::new();
        for o in objects {
            for i in 0..per {
                let mut x = o.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
                for j in 0..DESCRIPTOR_LEN as u64 {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    let jitter = ((i * 31 + j * 7) % 5) as i64 - 2;
                    out.push(((x % 160) as i64 + jitter).clamp(0, 255) as u8);
                }
            }
        }
        out
    }

    #[test]
    fn vlad_tells_images_of_different_content_apart() {
        let vocab = Vocabulary::train(
            &scene(0..40, 5),
            &VocabularyOptions {
                words: 8,
                max_training: 1000,
                iterations: 20,
            },
        )
        .expect("train");
        assert_eq!(vocab.len(), 8);
        let a = vocab.vlad(&scene(0..20, 2));
        let a2 = vocab.vlad(&scene(0..20, 3));
        let b = vocab.vlad(&scene(20..40, 2));
        let dot = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| p * q).sum::<f32>();
        assert!((dot(&a, &a) - 1.0).abs() < 1e-4);
        assert!(
            dot(&a, &a2) > dot(&a, &b) + 0.3,
            "{} vs {}",
            dot(&a, &a2),
            dot(&a, &b)
        );
    }

    #[test]
    fn too_few_descriptors_is_an_error() {
        let err = Vocabulary::train(&[0u8; DESCRIPTOR_LEN * 3], &VocabularyOptions::default());
        assert!(err.is_err());
    }
}
