//! Per-feature normalizers fitted on training-split data only.
//!
//! The only way to feed data to [`Normalizer::fit`] is a [`TrainingBlock`], which can only be
//! made from a [`Tagged`] block whose split is a training split. A pipeline that holds every
//! split's data tagged with its split selects the training blocks with [`training_blocks`];
//! test-split data cannot reach the fit.

use serde::{Deserialize, Serialize};

use crate::error::SplitsError;
use crate::variant::Split;

/// Standard deviations below this count as zero: such a feature is only centred (scale 1).
pub const MIN_STD: f64 = 1e-8;

/// A row-major block of feature rows (e.g. one variant's observations) tagged with its split.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tagged<'a> {
    split: Split,
    features: usize,
    data: &'a [f64],
}

impl<'a> Tagged<'a> {
    /// Tags `data` (rows of `features` values, row-major) with its split.
    pub fn new(split: Split, features: usize, data: &'a [f64]) -> Result<Tagged<'a>, SplitsError> {
        if features == 0 || !data.len().is_multiple_of(features) {
            return Err(SplitsError::Shape(format!(
                "a block of {} values is not a whole number of rows of {features} features",
                data.len()
            )));
        }
        Ok(Tagged {
            split,
            features,
            data,
        })
    }

    /// The split of the block.
    pub fn split(&self) -> Split {
        self.split
    }
}

/// A block that is known to come from a training split.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainingBlock<'a>(Tagged<'a>);

impl<'a> TryFrom<Tagged<'a>> for TrainingBlock<'a> {
    type Error = SplitsError;

    fn try_from(block: Tagged<'a>) -> Result<TrainingBlock<'a>, SplitsError> {
        if block.split.is_training() {
            Ok(TrainingBlock(block))
        } else {
            Err(SplitsError::NotTraining(block.split))
        }
    }
}

/// The blocks of one training split (`train` or `corner_train`) among tagged blocks of all
/// splits; the others are left out.
pub fn training_blocks<'a, I>(
    blocks: I,
    training: Split,
) -> Result<impl Iterator<Item = TrainingBlock<'a>>, SplitsError>
where
    I: IntoIterator<Item = Tagged<'a>>,
{
    if !training.is_training() {
        return Err(SplitsError::NotTraining(training));
    }
    Ok(blocks
        .into_iter()
        .filter(move |b| b.split == training)
        .map(TrainingBlock))
}

/// Per-feature mean and standard deviation (population), fitted on one training split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalizer {
    /// The training split it was fitted on.
    pub split: Split,
    /// The number of rows it was fitted on.
    pub rows: u64,
    /// Per-feature mean.
    pub mean: Vec<f64>,
    /// Per-feature population standard deviation.
    pub std: Vec<f64>,
}

impl Normalizer {
    /// Fits mean and std over every row of the blocks, which must all come from the same
    /// training split. Blocks are merged with Chan et al.'s pairwise update (each block by two
    /// passes), so the result does not depend on how rows are cut into blocks beyond rounding.
    pub fn fit<'a>(
        blocks: impl IntoIterator<Item = TrainingBlock<'a>>,
    ) -> Result<Normalizer, SplitsError> {
        let mut split: Option<Split> = None;
        let mut features = 0;
        let mut rows = 0u64;
        let mut mean: Vec<f64> = Vec::new();
        let mut m2: Vec<f64> = Vec::new();
        for TrainingBlock(block) in blocks {
            match split {
                None => {
                    split = Some(block.split);
                    features = block.features;
                    mean = vec![0.0; features];
                    m2 = vec![0.0; features];
                }
                Some(s) if s != block.split => {
                    return Err(SplitsError::MixedTraining(s, block.split));
                }
                Some(_) if block.features != features => {
                    return Err(SplitsError::Shape(format!(
                        "a block has {} features, the first had {features}",
                        block.features
                    )));
                }
                Some(_) => {}
            }
            if let Some(bad) = block.data.iter().find(|v| !v.is_finite()) {
                return Err(SplitsError::NonFinite(format!(
                    "training value {bad} in the normalizer input"
                )));
            }
            let n = (block.data.len() / features) as u64;
            if n == 0 {
                continue;
            }
            for j in 0..features {
                let column = block.data.iter().skip(j).step_by(features);
                let block_mean = column.clone().sum::<f64>() / n as f64;
                let block_m2: f64 = column.map(|v| (v - block_mean) * (v - block_mean)).sum();
                let total = (rows + n) as f64;
                let delta = block_mean - mean[j];
                mean[j] += delta * n as f64 / total;
                m2[j] += block_m2 + delta * delta * rows as f64 * n as f64 / total;
            }
            rows += n;
        }
        let split = split.ok_or(SplitsError::Empty("normalizer input"))?;
        if rows == 0 {
            return Err(SplitsError::Empty("normalizer input"));
        }
        let std = m2.iter().map(|v| (v / rows as f64).sqrt()).collect();
        Ok(Normalizer {
            split,
            rows,
            mean,
            std,
        })
    }

    /// The number of features.
    pub fn features(&self) -> usize {
        self.mean.len()
    }

    /// The per-feature scale used to normalize: the std, or 1 where it is below [`MIN_STD`].
    pub fn scales(&self) -> Vec<f64> {
        self.std
            .iter()
            .map(|&s| if s < MIN_STD { 1.0 } else { s })
            .collect()
    }

    /// The features whose std is below [`MIN_STD`] (centred only).
    pub fn degenerate_features(&self) -> Vec<usize> {
        (0..self.features())
            .filter(|&j| self.std[j] < MIN_STD)
            .collect()
    }

    /// Normalizes rows in place: `(x - mean) / scale`.
    pub fn normalize(&self, rows: &mut [f64]) -> Result<(), SplitsError> {
        self.check(rows)?;
        let scales = self.scales();
        for row in rows.chunks_exact_mut(self.features()) {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&scales) {
                *x = (*x - m) / s;
            }
        }
        Ok(())
    }

    /// Inverts [`Normalizer::normalize`] in place.
    pub fn denormalize(&self, rows: &mut [f64]) -> Result<(), SplitsError> {
        self.check(rows)?;
        let scales = self.scales();
        for row in rows.chunks_exact_mut(self.features()) {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&scales) {
                *x = *x * s + m;
            }
        }
        Ok(())
    }

    fn check(&self, rows: &[f64]) -> Result<(), SplitsError> {
        if self.features() == 0 || !rows.len().is_multiple_of(self.features()) {
            return Err(SplitsError::Shape(format!(
                "{} values are not whole rows of {} features",
                rows.len(),
                self.features()
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn train(data: &[f64], features: usize) -> TrainingBlock<'_> {
        Tagged::new(Split::Train, features, data)
            .unwrap()
            .try_into()
            .unwrap()
    }

    #[test]
    fn known_mean_and_std() {
        let a = [1.0, 10.0, 3.0, 10.0];
        let b = [5.0, 10.0];
        let n = Normalizer::fit([train(&a, 2), train(&b, 2)]).unwrap();
        assert_eq!(n.rows, 3);
        assert!((n.mean[0] - 3.0).abs() < 1e-12);
        assert!((n.std[0] - (8.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(n.mean[1], 10.0);
        assert_eq!(n.std[1], 0.0);
        assert_eq!(n.degenerate_features(), [1]);
        assert_eq!(n.scales()[1], 1.0);
        let mut rows = [3.0, 12.0];
        n.normalize(&mut rows).unwrap();
        assert!(rows[0].abs() < 1e-12);
        assert!((rows[1] - 2.0).abs() < 1e-12);
        n.denormalize(&mut rows).unwrap();
        assert!((rows[0] - 3.0).abs() < 1e-12 && (rows[1] - 12.0).abs() < 1e-12);
        let back: Normalizer = serde_json::from_str(&serde_json::to_string(&n).unwrap()).unwrap();
        assert_eq!(back, n);
    }

    #[test]
    fn test_split_data_is_refused() {
        let data = [1.0, 2.0];
        for split in [
            Split::Interpolation,
            Split::Extrapolation,
            Split::Composition,
            Split::CornerTest,
        ] {
            let tagged = Tagged::new(split, 1, &data).unwrap();
            assert!(matches!(
                TrainingBlock::try_from(tagged),
                Err(SplitsError::NotTraining(s)) if s == split
            ));
            assert!(training_blocks([tagged], split).is_err());
        }
        let mixed = [train(&data, 1), {
            let t = Tagged::new(Split::CornerTrain, 1, &data).unwrap();
            TrainingBlock::try_from(t).unwrap()
        }];
        assert!(matches!(
            Normalizer::fit(mixed),
            Err(SplitsError::MixedTraining(Split::Train, Split::CornerTrain))
        ));
        assert!(matches!(
            Normalizer::fit(Vec::new()),
            Err(SplitsError::Empty(_))
        ));
        assert!(Tagged::new(Split::Train, 2, &[1.0, 2.0, 3.0]).is_err());
        let nan = [f64::NAN];
        assert!(matches!(
            Normalizer::fit([train(&nan, 1)]),
            Err(SplitsError::NonFinite(_))
        ));
    }

    proptest! {
        /// Adding test-split data anywhere among the tagged blocks never changes the normalizer.
        #[test]
        fn test_split_data_never_changes_the_normalizer(
            train_rows in proptest::collection::vec(proptest::array::uniform3(-5.0f64..5.0), 1..40),
            test_rows in proptest::collection::vec(proptest::array::uniform3(-50.0f64..50.0), 1..40),
            split_at in 0usize..40,
            test_split in prop_oneof![
                Just(Split::Interpolation),
                Just(Split::Extrapolation),
                Just(Split::Composition),
                Just(Split::CornerTest),
                Just(Split::CornerTrain),
            ],
        ) {
            let train_flat: Vec<f64> = train_rows.iter().flatten().copied().collect();
            let test_flat: Vec<f64> = test_rows.iter().flatten().copied().collect();
            let cut = 3 * split_at.min(train_rows.len());
            let (t1, t2) = train_flat.split_at(cut);
            let only_train = vec![
                Tagged::new(Split::Train, 3, t1).unwrap(),
                Tagged::new(Split::Train, 3, t2).unwrap(),
            ];
            let with_test = vec![
                Tagged::new(test_split, 3, &test_flat).unwrap(),
                only_train[0],
                Tagged::new(test_split, 3, &test_flat[..3]).unwrap(),
                only_train[1],
            ];
            let a = Normalizer::fit(training_blocks(only_train, Split::Train).unwrap()).unwrap();
            let b = Normalizer::fit(training_blocks(with_test, Split::Train).unwrap()).unwrap();
            prop_assert_eq!(a, b);
        }

        /// Block merging agrees with a single pass over the concatenated rows.
        #[test]
        fn blocks_merge_like_one_pass(
            rows in proptest::collection::vec(proptest::array::uniform2(-1e3f64..1e3), 2..60),
            cut in 0usize..60,
        ) {
            let flat: Vec<f64> = rows.iter().flatten().copied().collect();
            let cut = 2 * cut.min(rows.len());
            let whole = Normalizer::fit([train(&flat, 2)]).unwrap();
            let parts = Normalizer::fit([train(&flat[..cut], 2), train(&flat[cut..], 2)]).unwrap();
            for j in 0..2 {
                prop_assert!((whole.mean[j] - parts.mean[j]).abs() < 1e-9);
                prop_assert!((whole.std[j] - parts.std[j]).abs() < 1e-9);
            }
        }
    }
}
