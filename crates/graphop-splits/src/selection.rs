//! Which test variants a profile evaluates: a stratified choice that keeps every kind of
//! held-out morphology a split defines.
//!
//! Each test variant belongs to one *stratum*, named by what makes it held out:
//!
//! | split | strata |
//! |---|---|
//! | `interpolation` | `<quantity>` (one factor off canonical), `combination` (several) |
//! | `extrapolation` | `<quantity>-low`, `<quantity>-high` (one factor outside the envelope), `multi-factor` |
//! | `composition` | one stratum per composition (its variant id) |
//! | `corner_test` | `corner` |
//! | `topology` | `canonical`, `<quantity>` (the one factor off canonical) |
//!
//! With a cap of `max` variants per split, strata are visited round-robin in the order of
//! their first member (generation order) and each gives its next unused member, until `max`
//! variants are chosen — but never fewer than one per stratum, so a cap below the number of
//! strata cannot drop a whole side or kind of a split. Training splits are always kept
//! whole. The choice is a pure function of the split set, so it is deterministic.

use crate::generate::SplitSet;
use crate::quantity::Quantity;
use crate::table::SplitTable;
use crate::variant::{Split, Variant};

/// One evaluated variant and why it was chosen.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Chosen {
    /// The variant id.
    pub id: String,
    /// Its split.
    pub split: String,
    /// The stratum it stands for.
    pub stratum: String,
}

/// The stratum of a test variant (module docs); training variants are `train`.
pub fn stratum(table: &SplitTable, variant: &Variant) -> String {
    let m = variant.morphology.multipliers();
    match variant.split {
        Split::Train | Split::CornerTrain => "train".into(),
        Split::CornerTest => "corner".into(),
        Split::Topology => match variant.morphology.changed_quantities().as_slice() {
            [] => "canonical".into(),
            [q] => q.to_string(),
            _ => "combination".into(),
        },
        Split::Composition => variant.id.clone(),
        Split::Interpolation => {
            let off: Vec<Quantity> = Quantity::ALL
                .into_iter()
                .filter(|&q| m.get(q) != 1.0)
                .collect();
            match (off.as_slice(), variant.morphology.overrides().is_empty()) {
                ([q], true) => q.to_string(),
                _ => "combination".into(),
            }
        }
        Split::Extrapolation => {
            let outside: Vec<(Quantity, &str)> = Quantity::ALL
                .into_iter()
                .filter_map(|q| {
                    let env = table.quantity(q).envelope;
                    let v = m.get(q);
                    (v < env.lo)
                        .then_some((q, "low"))
                        .or((v > env.hi).then_some((q, "high")))
                })
                .collect();
            match (
                outside.as_slice(),
                variant.morphology.overrides().is_empty(),
            ) {
                ([(q, side)], true) => format!("{q}-{side}"),
                _ => "multi-factor".into(),
            }
        }
    }
}

/// Keeps every training variant and a stratified choice of at most `max` (but at least one
/// per stratum) of each test split; `max == 0` keeps everything. Returns what was kept.
pub fn stratified(table: &SplitTable, set: &mut SplitSet, max: usize) -> Vec<Chosen> {
    let mut kept = Vec::with_capacity(set.variants.len());
    for split in Split::ALL {
        let members: Vec<&Variant> = set.split(split).collect();
        let take = if split.is_training() || max == 0 {
            members.clone()
        } else {
            choose(table, &members, max)
        };
        kept.extend(take.into_iter().cloned());
    }
    let chosen = kept
        .iter()
        .map(|v| Chosen {
            id: v.id.clone(),
            split: v.split.to_string(),
            stratum: stratum(table, v),
        })
        .collect();
    set.variants = kept;
    chosen
}

/// Round-robin over the strata of `members` (module docs), in generation order.
fn choose<'a>(table: &SplitTable, members: &[&'a Variant], max: usize) -> Vec<&'a Variant> {
    let mut strata: Vec<(String, Vec<&'a Variant>)> = Vec::new();
    for &v in members {
        let s = stratum(table, v);
        match strata.iter_mut().find(|(name, _)| *name == s) {
            Some((_, list)) => list.push(v),
            None => strata.push((s, vec![v])),
        }
    }
    let target = max.max(strata.len()).min(members.len());
    let mut picked: Vec<&'a Variant> = Vec::with_capacity(target);
    let mut round = 0;
    while picked.len() < target {
        for (_, list) in &strata {
            if picked.len() == target {
                break;
            }
            if let Some(&v) = list.get(round) {
                picked.push(v);
            }
        }
        round += 1;
    }
    // Generation order within the split, whatever order the rounds picked them in.
    members
        .iter()
        .copied()
        .filter(|v| picked.iter().any(|p| p.id == v.id))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{SplitSpec, generate};
    use std::collections::BTreeSet;

    fn quick_like() -> (SplitTable, SplitSet) {
        let table = crate::table::tests::shipped();
        let mut spec = SplitSpec::new(12, 2, 1, 2, 8, 4);
        spec.lhs_restarts = 2;
        spec.lhs_iterations_per_point = 50;
        let set = generate(&table, "hopper", &spec, 0).unwrap();
        (table, set)
    }

    #[test]
    fn every_extrapolation_side_and_interpolation_kind_survives_a_small_cap() {
        let (table, mut set) = quick_like();
        let chosen = stratified(&table, &mut set, 3);
        let strata = |split: &str| -> BTreeSet<String> {
            chosen
                .iter()
                .filter(|c| c.split == split)
                .map(|c| c.stratum.clone())
                .collect()
        };
        let extrapolation = strata("extrapolation");
        for q in Quantity::ALL {
            for side in ["low", "high"] {
                assert!(
                    extrapolation.contains(&format!("{q}-{side}")),
                    "{q}-{side} missing: {extrapolation:?}"
                );
            }
        }
        assert!(extrapolation.contains("multi-factor"));
        let interpolation = strata("interpolation");
        assert!(interpolation.contains("combination"), "{interpolation:?}");
        assert_eq!(interpolation.len(), Quantity::COUNT + 1);
        assert_eq!(strata("composition").len(), set.count(Split::Composition));
        // Training splits whole; the kept set is what the list says.
        assert_eq!(set.count(Split::Train), 12);
        assert_eq!(chosen.len(), set.variants.len());
    }

    #[test]
    fn the_cap_holds_when_it_exceeds_the_strata_and_zero_keeps_all() {
        let (table, full) = quick_like();
        let mut set = full.clone();
        stratified(&table, &mut set, 8);
        assert_eq!(set.count(Split::Interpolation), 8);
        let mut all = full.clone();
        stratified(&table, &mut all, 0);
        assert_eq!(all, full);
    }
}
