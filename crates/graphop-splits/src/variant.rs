//! The split a variant belongs to and the variant record itself.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::groups::FamilyGroups;
use crate::morphology::{Morphology, PlannedEdit};

/// The split of a variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Training morphologies: maximin Latin hypercube over the envelope.
    Train,
    /// Unseen listed values and combinations inside the envelope.
    Interpolation,
    /// Values outside the envelope.
    Extrapolation,
    /// The table's held-out compositions (a joint extrapolation).
    Composition,
    /// Training morphologies of the compositional split: the envelope minus its corners.
    CornerTrain,
    /// Test morphologies inside a left-out corner.
    CornerTest,
    /// The paper's within-family topology extension: morphologies with one more link at the
    /// end of each distal chain ([`Morphology::extra_links`]), evaluated against `train`.
    Topology,
}

impl Split {
    /// Every split, in manifest order.
    pub const ALL: [Split; 7] = [
        Split::Train,
        Split::Interpolation,
        Split::Extrapolation,
        Split::Composition,
        Split::CornerTrain,
        Split::CornerTest,
        Split::Topology,
    ];

    /// The snake_case name used in the JSON manifest.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Interpolation => "interpolation",
            Split::Extrapolation => "extrapolation",
            Split::Composition => "composition",
            Split::CornerTrain => "corner_train",
            Split::CornerTest => "corner_test",
            Split::Topology => "topology",
        }
    }

    /// Whether models are fitted on this split (`train`, `corner_train`).
    pub fn is_training(self) -> bool {
        matches!(self, Split::Train | Split::CornerTrain)
    }

    /// The training split that this split is evaluated against: `corner_train` for the
    /// compositional corner split, `train` for every other split.
    pub fn training_split(self) -> Split {
        match self {
            Split::CornerTrain | Split::CornerTest => Split::CornerTrain,
            _ => Split::Train,
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One generated morphology variant of a family.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    /// The stable id, [`Morphology::id`] of the family.
    pub id: String,
    /// Its split.
    pub split: Split,
    /// Its multipliers and overrides.
    pub morphology: Morphology,
    /// Normalized distance to the nearest morphology of its [`Split::training_split`] (other
    /// than itself).
    pub nearest_train_distance: f64,
}

impl Variant {
    /// The MJCF edits this variant implies ([`Morphology::edits`]).
    pub fn edits(&self, groups: &FamilyGroups) -> Vec<PlannedEdit> {
        self.morphology.edits(groups)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_match_serde() {
        for s in Split::ALL {
            assert_eq!(
                serde_json::to_string(&s).unwrap(),
                format!("\"{}\"", s.name())
            );
            assert!(s.training_split().is_training());
        }
        assert_eq!(Split::CornerTest.training_split(), Split::CornerTrain);
        assert_eq!(Split::Composition.training_split(), Split::Train);
        assert_eq!(Split::Topology.training_split(), Split::Train);
        assert!(!Split::Topology.is_training());
    }
}
