//! Generation of a family's split set from the table, a [`SplitSpec`] and a seed.
//!
//! Every stage draws from its own ChaCha8 stream of the seed (train 0, interpolation 1,
//! extrapolation 2, corner_train 3, corner_test 4), so changing one split's size leaves the
//! others unchanged. The normalized designs depend on the family only through the quantities
//! that apply to it (`families.<name>.quantities`, all five by default): the Latin hypercubes
//! span those dimensions, every other quantity stays exactly canonical, and compositions and
//! corners that change another quantity are dropped. Families with the same quantities share
//! their designs; ids, body groups and distances with overrides differ.

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::SplitsError;
use crate::groups::FamilyGroups;
use crate::lhs::{MaximinConfig, maximin_lhs};
use crate::morphology::Morphology;
use crate::quantity::{Multipliers, Quantity};
use crate::space::{Point, euclidean};
use crate::table::{Corner, Side, SplitTable};
use crate::variant::{Split, Variant};

/// How many morphologies of each split to generate (the benchmark profiles set these).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitSpec {
    /// Training morphologies (maximin Latin hypercube), at least 2.
    pub train: usize,
    /// Random combinations of listed interpolation values, on top of the one-factor variants
    /// at every listed value.
    pub interpolation_combinations: usize,
    /// Evenly spaced one-factor values per extrapolation range (both ends included when >= 2,
    /// the midpoint when 1), at least 1.
    pub extrapolation_per_side: usize,
    /// Random multi-factor extrapolations.
    pub extrapolation_multi_factor: usize,
    /// Training morphologies of the compositional corner split (0, or at least 2).
    pub corner_train: usize,
    /// Test morphologies inside the corners.
    pub corner_test: usize,
    /// Morphologies of the `topology` split (0: none): the canonical parameters, then one
    /// quantity at a listed interpolation value (round robin over the family's quantities),
    /// each with one link appended to every distal chain. Left out of the serialized spec
    /// when 0.
    #[serde(default, skip_serializing_if = "crate::is_zero")]
    pub topology: usize,
    /// Random starts of the maximin search.
    #[serde(default = "default_lhs_restarts")]
    pub lhs_restarts: usize,
    /// Swap proposals per start and per design point.
    #[serde(default = "default_lhs_iterations_per_point")]
    pub lhs_iterations_per_point: usize,
    /// Rejection sampling gives up after this many draws per requested morphology.
    #[serde(default = "default_max_draws_per_variant")]
    pub max_draws_per_variant: usize,
}

fn default_lhs_restarts() -> usize {
    8
}

fn default_lhs_iterations_per_point() -> usize {
    400
}

fn default_max_draws_per_variant() -> usize {
    1000
}

impl SplitSpec {
    /// A spec with the given sizes and the default search settings.
    pub fn new(
        train: usize,
        interpolation_combinations: usize,
        extrapolation_per_side: usize,
        extrapolation_multi_factor: usize,
        corner_train: usize,
        corner_test: usize,
    ) -> SplitSpec {
        SplitSpec {
            train,
            interpolation_combinations,
            extrapolation_per_side,
            extrapolation_multi_factor,
            corner_train,
            corner_test,
            topology: 0,
            lhs_restarts: default_lhs_restarts(),
            lhs_iterations_per_point: default_lhs_iterations_per_point(),
            max_draws_per_variant: default_max_draws_per_variant(),
        }
    }

    fn validate(&self, table: &SplitTable) -> Result<(), SplitsError> {
        let fail = |field, message: &str| {
            Err(SplitsError::Spec {
                field,
                message: message.to_string(),
            })
        };
        if self.train < 2 {
            return fail("train", "needs at least 2 training morphologies");
        }
        if self.extrapolation_per_side < 1 {
            return fail("extrapolation_per_side", "needs at least 1 value per side");
        }
        if self.corner_train == 1 {
            return fail("corner_train", "needs 0 or at least 2 morphologies");
        }
        if self.corner_test > 0 && self.corner_train == 0 {
            return fail(
                "corner_test",
                "corner_test morphologies need a corner_train design",
            );
        }
        if self.corner_train > 0 && table.corners().is_empty() {
            return fail("corner_train", "the split table defines no corners");
        }
        if self.lhs_restarts < 1 {
            return fail("lhs_restarts", "needs at least 1 restart");
        }
        if self.max_draws_per_variant < 1 {
            return fail("max_draws_per_variant", "needs at least 1 draw");
        }
        Ok(())
    }
}

/// The generated variants of one family.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitSet {
    /// The family name.
    pub family: String,
    /// The exclusion radius the interpolation and corner_test points respect.
    pub exclusion_radius: f64,
    /// The seed it was generated from.
    pub seed: u64,
    /// The sizes it was generated with.
    pub spec: SplitSpec,
    /// The body groups of the family.
    pub groups: FamilyGroups,
    /// Every variant, grouped by split in [`Split::ALL`] order.
    pub variants: Vec<Variant>,
}

impl SplitSet {
    /// The variants of one split, in generation order.
    pub fn split(&self, split: Split) -> impl Iterator<Item = &Variant> {
        self.variants.iter().filter(move |v| v.split == split)
    }

    /// The number of variants of one split.
    pub fn count(&self, split: Split) -> usize {
        self.split(split).count()
    }
}

enum Stream {
    Train = 0,
    Interpolation = 1,
    Extrapolation = 2,
    CornerTrain = 3,
    CornerTest = 4,
}

fn stream(seed: u64, which: Stream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(which as u64);
    rng
}

/// The one-factor interpolation points of the family's quantities (one per listed value,
/// others canonical): the training design is constrained to keep the exclusion radius from
/// each of them, so every listed value survives as a one-factor interpolation variant.
fn one_factor_interpolation(table: &SplitTable, quantities: &[Quantity]) -> Vec<(Quantity, f64)> {
    quantities
        .iter()
        .flat_map(|&q| table.quantity(q).interpolation.iter().map(move |&v| (q, v)))
        .collect()
}

/// The family's quantities as validated by the table (an entry built in code is checked here).
fn family_quantities(family: &str, groups: &FamilyGroups) -> Result<Vec<Quantity>, SplitsError> {
    groups.quantities().map_err(|message| SplitsError::Invalid {
        origin: "split table".into(),
        field: format!("families.{family}.quantities"),
        message,
    })
}

/// A design over the family's quantities in the normalized space: the Latin hypercube
/// coordinates `p[i]` of `quantities[i]`, every other coordinate at the canonical point.
struct Lift<'a> {
    table: &'a SplitTable,
    quantities: &'a [Quantity],
    canonical: Point,
}

impl<'a> Lift<'a> {
    fn new(table: &'a SplitTable, quantities: &'a [Quantity]) -> Lift<'a> {
        Lift {
            table,
            quantities,
            canonical: table.normalized(&Multipliers::CANONICAL),
        }
    }

    /// The normalized point of a design point.
    fn point(&self, p: &[f64]) -> Point {
        let mut u = self.canonical;
        for (&q, &x) in self.quantities.iter().zip(p) {
            u[q.index()] = x;
        }
        u
    }

    /// The multipliers of a normalized point: the family's quantities denormalized, every
    /// other quantity exactly 1.
    fn multipliers(&self, u: &Point) -> Multipliers {
        let mut m = Multipliers::CANONICAL;
        for &q in self.quantities {
            m.set(q, self.table.denormalize(q, u[q.index()]));
        }
        m
    }
}

struct Builder<'a> {
    table: &'a SplitTable,
    groups: &'a FamilyGroups,
    family: &'a str,
    variants: Vec<Variant>,
    first_split: HashMap<String, Split>,
}

impl Builder<'_> {
    fn nearest(&self, morphology: &Morphology, training: Split, skip: Option<&str>) -> f64 {
        self.variants
            .iter()
            .filter(|v| v.split == training && Some(v.id.as_str()) != skip)
            .map(|v| self.table.distance(self.groups, morphology, &v.morphology))
            .fold(f64::INFINITY, f64::min)
    }

    fn contains(&self, id: &str) -> bool {
        self.first_split.contains_key(id)
    }

    /// Adds a variant; an id that already exists is an error.
    fn push(&mut self, split: Split, morphology: Morphology) -> Result<(), SplitsError> {
        let id = morphology.id(self.family);
        if let Some(first) = self.first_split.get(&id) {
            return Err(SplitsError::DuplicateId {
                id,
                first: first.name(),
                second: split.name(),
            });
        }
        self.first_split.insert(id.clone(), split);
        let nearest_train_distance = if split.is_training() {
            0.0 // Filled once the whole training design is in.
        } else {
            self.nearest(&morphology, split.training_split(), None)
        };
        self.variants.push(Variant {
            id,
            split,
            morphology,
            nearest_train_distance,
        });
        Ok(())
    }

    fn push_design(&mut self, split: Split, points: &[Multipliers]) -> Result<(), SplitsError> {
        for &m in points {
            self.push(split, Morphology::from_multipliers(m)?)?;
        }
        let distances: Vec<f64> = self
            .variants
            .iter()
            .filter(|v| v.split == split)
            .map(|v| self.nearest(&v.morphology, split, Some(&v.id)))
            .collect();
        for (v, d) in self
            .variants
            .iter_mut()
            .filter(|v| v.split == split)
            .zip(distances)
        {
            v.nearest_train_distance = d;
        }
        Ok(())
    }
}

/// A maximin Latin hypercube of `points` morphologies over the family's quantities, none of
/// whose normalized points is `infeasible`.
fn design(
    spec: &SplitSpec,
    lift: &Lift,
    points: usize,
    what: &'static str,
    infeasible: impl Fn(&Point) -> bool,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Multipliers>, SplitsError> {
    let config = MaximinConfig {
        points,
        dims: lift.quantities.len(),
        restarts: spec.lhs_restarts,
        iterations: spec.lhs_iterations_per_point * points,
    };
    let found = maximin_lhs(&config, |p: &[f64]| infeasible(&lift.point(p)), rng);
    if found.violations > 0 {
        return Err(SplitsError::Infeasible {
            what,
            points,
            violations: found.violations,
            restarts: spec.lhs_restarts,
        });
    }
    Ok(found
        .design
        .points()
        .map(|p| lift.multipliers(&lift.point(p)))
        .collect())
}

/// Evenly spaced values over `[lo, hi]`, ends included (`count >= 2`), or its midpoint.
fn evenly_spaced(lo: f64, hi: f64, count: usize) -> Vec<f64> {
    if count == 1 {
        return vec![0.5 * (lo + hi)];
    }
    (0..count)
        .map(|i| {
            if i + 1 == count {
                hi
            } else {
                lo + (hi - lo) * i as f64 / (count - 1) as f64
            }
        })
        .collect()
}

/// Generates the split set of one family, over the quantities that apply to it (`q` below;
/// every other quantity stays canonical in every variant).
///
/// - `train`: a maximin Latin hypercube of `spec.train` points over the envelope of `q`,
///   constrained to keep the exclusion radius from every one-factor interpolation point.
/// - `interpolation`: the canonical model with one quantity of `q` at each listed value, then
///   `spec.interpolation_combinations` random combinations of listed values (every quantity of
///   `q` at one of its listed values), each redrawn while within the exclusion radius of a
///   training point or already present.
/// - `extrapolation`: one quantity of `q` at `spec.extrapolation_per_side` evenly spaced values
///   of each of its two ranges, then `spec.extrapolation_multi_factor` random morphologies with
///   2 to `|q|` quantities drawn uniformly from a random side's range (the others canonical).
/// - `composition`: the table's compositions that change only quantities of `q`.
/// - `corner_train`: a maximin Latin hypercube over `q` avoiding every corner of the table
///   spanned by quantities of `q` (the corners that apply).
/// - `corner_test`: round robin over the corners that apply, the corner's quantities uniform
///   inside it, the others canonical, redrawn while within the exclusion radius of a
///   corner_train point.
/// - `topology`: the first `spec.topology` of [`topology_parameters`], each with one link
///   appended to every distal chain (the family's distal bodies must be leaves).
pub fn generate(
    table: &SplitTable,
    family: &str,
    spec: &SplitSpec,
    seed: u64,
) -> Result<SplitSet, SplitsError> {
    spec.validate(table)?;
    let groups = table.family(family)?;
    let quantities = family_quantities(family, groups)?;
    let corners: Vec<&Corner> = table
        .corners()
        .iter()
        .filter(|c| c.applies_to(&quantities))
        .collect();
    if spec.corner_train > 0 && corners.is_empty() {
        return Err(SplitsError::Spec {
            field: "corner_train",
            message: format!("no corner of the split table applies to family `{family}`"),
        });
    }
    let lift = Lift::new(table, &quantities);
    let mut b = Builder {
        table,
        groups,
        family,
        variants: Vec::new(),
        first_split: HashMap::new(),
    };
    train_and_one_factor_interpolation(&mut b, spec, &lift, seed)?;
    interpolation_combinations(&mut b, spec, &quantities, seed)?;
    extrapolation(&mut b, spec, &quantities, seed)?;
    for c in table
        .compositions()
        .iter()
        .filter(|c| c.applies_to(&quantities))
    {
        b.push(Split::Composition, c.morphology.clone())?;
    }
    if spec.corner_train > 0 {
        corner_split(&mut b, spec, &lift, &corners, seed)?;
    }
    topology_split(&mut b, spec, &quantities)?;
    Ok(SplitSet {
        family: family.to_string(),
        exclusion_radius: table.exclusion_radius(),
        seed,
        spec: *spec,
        groups: groups.clone(),
        variants: b.variants,
    })
}

/// The training design and the one-factor interpolation variants it keeps the radius from.
fn train_and_one_factor_interpolation(
    b: &mut Builder,
    spec: &SplitSpec,
    lift: &Lift,
    seed: u64,
) -> Result<(), SplitsError> {
    let table = b.table;
    let radius = table.exclusion_radius();
    let anchors: Vec<(Quantity, f64, Point)> = one_factor_interpolation(table, lift.quantities)
        .into_iter()
        .map(|(q, v)| (q, v, table.normalized(&Multipliers::one_factor(q, v))))
        .collect();
    let near_anchor = |u: &Point| anchors.iter().any(|(_, _, a)| euclidean(u, a) < radius);
    let train = design(
        spec,
        lift,
        spec.train,
        "train",
        near_anchor,
        &mut stream(seed, Stream::Train),
    )?;
    b.push_design(Split::Train, &train)?;

    for &(q, v, _) in &anchors {
        let m = Morphology::from_multipliers(Multipliers::one_factor(q, v))?;
        let d = b.nearest(&m, Split::Train, None);
        if d < radius {
            return Err(SplitsError::ExclusionViolated {
                quantity: q,
                value: v,
                distance: d,
                radius,
            });
        }
        b.push(Split::Interpolation, m)?;
    }
    Ok(())
}

/// The parameters of the `topology` split, in order: the canonical model, then one quantity
/// of `quantities` at one of its listed interpolation values, round robin over the quantities
/// (each quantity's first listed value, then each one's second, …). A topology variant's
/// parameters are thus canonical or seen-like, so the split isolates the new link.
pub fn topology_parameters(table: &SplitTable, quantities: &[Quantity]) -> Vec<Multipliers> {
    let lists: Vec<&[f64]> = quantities
        .iter()
        .map(|&q| table.quantity(q).interpolation.as_slice())
        .collect();
    let longest = lists.iter().map(|l| l.len()).max().unwrap_or(0);
    let mut out = vec![Multipliers::CANONICAL];
    for k in 0..longest {
        for (&q, list) in quantities.iter().zip(&lists) {
            if let Some(&v) = list.get(k) {
                out.push(Multipliers::one_factor(q, v));
            }
        }
    }
    out
}

/// The `topology` split: the first `spec.topology` parameter sets of
/// [`topology_parameters`], each with one appended link.
fn topology_split(
    b: &mut Builder,
    spec: &SplitSpec,
    quantities: &[Quantity],
) -> Result<(), SplitsError> {
    let all = topology_parameters(b.table, quantities);
    if spec.topology > all.len() {
        return Err(SplitsError::Spec {
            field: "topology",
            message: format!(
                "asks for {} morphologies, the family has {} (canonical and one per listed interpolation value)",
                spec.topology,
                all.len()
            ),
        });
    }
    for m in all.into_iter().take(spec.topology) {
        b.push(
            Split::Topology,
            Morphology::from_multipliers(m)?.with_extra_links(1)?,
        )?;
    }
    Ok(())
}

/// Rejection sampling of `wanted` variants of `split`: `draw(builder, accepted)` proposes one,
/// or `None` to draw again; each proposal is pushed. Gives up after `max_draws` draws per
/// wanted variant.
fn sample(
    b: &mut Builder,
    split: Split,
    wanted: usize,
    max_draws: usize,
    mut draw: impl FnMut(&Builder, usize) -> Result<Option<Morphology>, SplitsError>,
) -> Result<(), SplitsError> {
    let limit = wanted.saturating_mul(max_draws);
    let (mut accepted, mut attempts) = (0, 0);
    while accepted < wanted {
        if attempts == limit {
            return Err(SplitsError::Exhausted {
                split: split.name(),
                attempts,
                accepted,
                wanted,
            });
        }
        attempts += 1;
        if let Some(m) = draw(b, accepted)? {
            b.push(split, m)?;
            accepted += 1;
        }
    }
    Ok(())
}

/// Random combinations of listed interpolation values of the family's quantities.
fn interpolation_combinations(
    b: &mut Builder,
    spec: &SplitSpec,
    quantities: &[Quantity],
    seed: u64,
) -> Result<(), SplitsError> {
    let table = b.table;
    let mut rng = stream(seed, Stream::Interpolation);
    let wanted = spec.interpolation_combinations;
    sample(
        b,
        Split::Interpolation,
        wanted,
        spec.max_draws_per_variant,
        |b, _| {
            let values = Quantity::ALL.map(|q| {
                if !quantities.contains(&q) {
                    return 1.0;
                }
                let listed = &table.quantity(q).interpolation;
                listed[rng.random_range(0..listed.len())]
            });
            let m = Morphology::from_multipliers(Multipliers::from_array(values))?;
            let taken = b.contains(&m.id(b.family))
                || b.nearest(&m, Split::Train, None) < table.exclusion_radius();
            Ok((!taken).then_some(m))
        },
    )
}

/// The one-factor extrapolations of every quantity of the family over both ranges, then the
/// random multi-factor ones.
fn extrapolation(
    b: &mut Builder,
    spec: &SplitSpec,
    quantities: &[Quantity],
    seed: u64,
) -> Result<(), SplitsError> {
    let table = b.table;
    for &q in quantities {
        for side in [Side::Low, Side::High] {
            let range = table.quantity(q).extrapolation(side);
            for v in evenly_spaced(range.lo, range.hi, spec.extrapolation_per_side) {
                b.push(
                    Split::Extrapolation,
                    Morphology::from_multipliers(Multipliers::one_factor(q, v))?,
                )?;
            }
        }
    }
    let mut rng = stream(seed, Stream::Extrapolation);
    let wanted = spec.extrapolation_multi_factor;
    let n = quantities.len();
    sample(
        b,
        Split::Extrapolation,
        wanted,
        spec.max_draws_per_variant,
        |b, _| {
            let k = rng.random_range(2..=n);
            let mut order = quantities.to_vec();
            for i in 0..k {
                let j = rng.random_range(i..n);
                order.swap(i, j);
            }
            let mut multipliers = Multipliers::CANONICAL;
            for &q in &order[..k] {
                let side = if rng.random_bool(0.5) {
                    Side::High
                } else {
                    Side::Low
                };
                let range = table.quantity(q).extrapolation(side);
                multipliers.set(q, rng.random_range(range.lo..=range.hi));
            }
            let m = Morphology::from_multipliers(multipliers)?;
            Ok((!b.contains(&m.id(b.family))).then_some(m))
        },
    )
}

/// The compositional corner split over the corners that apply to the family.
fn corner_split(
    b: &mut Builder,
    spec: &SplitSpec,
    lift: &Lift,
    corners: &[&Corner],
    seed: u64,
) -> Result<(), SplitsError> {
    let table = b.table;
    let in_corner = |u: &Point| corners.iter().any(|c| c.contains(u));
    let corner_train = design(
        spec,
        lift,
        spec.corner_train,
        "corner_train",
        in_corner,
        &mut stream(seed, Stream::CornerTrain),
    )?;
    b.push_design(Split::CornerTrain, &corner_train)?;

    let mut rng = stream(seed, Stream::CornerTest);
    let wanted = spec.corner_test;
    sample(
        b,
        Split::CornerTest,
        wanted,
        spec.max_draws_per_variant,
        |b, accepted| {
            let corner = corners[accepted % corners.len()];
            let mut u = table.normalized(&Multipliers::CANONICAL);
            for &(q, side) in &corner.sides {
                u[q.index()] = match side {
                    Side::High => rng.random_range(1.0 - corner.width..=1.0),
                    Side::Low => rng.random_range(0.0..=corner.width),
                };
            }
            if !corner.contains(&u) {
                return Ok(None); // Drawn exactly on the corner's boundary.
            }
            let mut multipliers = Multipliers::CANONICAL;
            for &(q, _) in &corner.sides {
                multipliers.set(q, table.denormalize(q, u[q.index()]));
            }
            let m = Morphology::from_multipliers(multipliers)?;
            let taken = b.contains(&m.id(b.family))
                || b.nearest(&m, Split::CornerTrain, None) < table.exclusion_radius();
            Ok((!taken).then_some(m))
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::table::tests::{SHIPPED, shipped};
    use proptest::prelude::*;

    fn small_spec() -> SplitSpec {
        SplitSpec {
            lhs_restarts: 2,
            lhs_iterations_per_point: 150,
            ..SplitSpec::new(16, 12, 3, 6, 16, 8)
        }
    }

    #[test]
    fn every_family_meets_the_acceptance_properties() {
        let table = shipped();
        let spec = small_spec();
        for family in ["hopper", "walker2d", "half_cheetah", "swimmer", "ant"] {
            let set = generate(&table, family, &spec, 11).unwrap();
            assert_eq!(crate::audit::audit(&table, &set), Ok(()), "{family}");
        }
    }

    /// A family that lists its quantities varies only those: Swimmer (no joint damping) has
    /// a 4-D training design, no damping variant and no composition that changes damping.
    #[test]
    fn a_family_varies_only_its_quantities() {
        let table = shipped();
        let spec = small_spec();
        let set = generate(&table, "swimmer", &spec, 11).unwrap();
        assert!(set.variants.iter().all(|v| {
            v.morphology.multipliers().joint_damping == 1.0
                && !v
                    .morphology
                    .changed_quantities()
                    .contains(&Quantity::JointDamping)
        }));
        let damping = table.quantity(Quantity::JointDamping).interpolation.len();
        let hopper = generate(&table, "hopper", &spec, 11).unwrap();
        assert_eq!(
            set.count(Split::Interpolation),
            hopper.count(Split::Interpolation) - damping
        );
        assert_eq!(
            set.count(Split::Extrapolation),
            hopper.count(Split::Extrapolation) - 2 * spec.extrapolation_per_side
        );
        assert_eq!(set.count(Split::Composition), 3);
        assert_eq!(set.count(Split::Train), spec.train);
        assert_eq!(set.count(Split::CornerTest), spec.corner_test);
    }

    /// Listing all five quantities is the same as listing none (the three planar families'
    /// sets are unchanged by the per-family quantities).
    #[test]
    fn listing_every_quantity_changes_nothing() {
        let listed = SHIPPED.replace(
            "[families.hopper]\n",
            "[families.hopper]\nquantities = [\"actuator_gear\", \"link_length\", \"link_mass\", \"torso_mass\", \"joint_damping\"]\n",
        );
        assert_ne!(listed, SHIPPED);
        let listed = SplitTable::parse(&listed, "t.toml").unwrap();
        let a = generate(&shipped(), "hopper", &small_spec(), 4).unwrap();
        let b = generate(&listed, "hopper", &small_spec(), 4).unwrap();
        assert_eq!(a.variants, b.variants);
    }

    #[test]
    fn corners_must_apply_to_the_family() {
        let text = SHIPPED.replace(
            "quantities = [\"link_length\", \"link_mass\", \"torso_mass\", \"actuator_gear\"]",
            "quantities = [\"link_length\", \"joint_damping\"]",
        );
        let table = SplitTable::parse(&text, "t.toml").unwrap();
        match generate(&table, "swimmer", &small_spec(), 0) {
            Err(SplitsError::Spec { field, message }) => {
                assert_eq!(field, "corner_train");
                assert!(message.contains("swimmer"), "{message}");
            }
            other => panic!("expected Spec(corner_train), got {other:?}"),
        }
        // 4 x 4 combinations of two listed sets, some inside the radius of training.
        let no_corners = SplitSpec {
            corner_train: 0,
            corner_test: 0,
            interpolation_combinations: 2,
            ..small_spec()
        };
        let set = generate(&table, "swimmer", &no_corners, 0).unwrap();
        assert_eq!(crate::audit::audit(&table, &set), Ok(()));
        assert_eq!(set.count(Split::Composition), 0);
    }

    #[test]
    fn generation_is_deterministic_and_streams_are_independent() {
        let table = shipped();
        let spec = small_spec();
        let a = generate(&table, "hopper", &spec, 5).unwrap();
        assert_eq!(a, generate(&table, "hopper", &spec, 5).unwrap());
        let other_seed = generate(&table, "hopper", &spec, 6).unwrap();
        assert_ne!(
            a.split(Split::Train).next(),
            other_seed.split(Split::Train).next()
        );
        // More interpolation combinations leave the training design and the extrapolation
        // draws unchanged.
        let more = SplitSpec {
            interpolation_combinations: 20,
            ..spec
        };
        let b = generate(&table, "hopper", &more, 5).unwrap();
        for split in [Split::Train, Split::Extrapolation, Split::CornerTrain] {
            assert!(
                a.split(split)
                    .map(|v| &v.id)
                    .eq(b.split(split).map(|v| &v.id))
            );
        }
        // The normalized design is shared by the families; the ids are not.
        let w = generate(&table, "walker2d", &spec, 5).unwrap();
        let mh: Vec<_> = a
            .split(Split::Train)
            .map(|v| v.morphology.clone())
            .collect();
        let mw: Vec<_> = w
            .split(Split::Train)
            .map(|v| v.morphology.clone())
            .collect();
        assert_eq!(mh, mw);
        assert_ne!(
            a.split(Split::Train).next().unwrap().id,
            w.split(Split::Train).next().unwrap().id
        );
    }

    #[test]
    fn bad_specs_and_impossible_requests_are_errors() {
        let table = shipped();
        let bad = |spec: SplitSpec, field: &str| match generate(&table, "hopper", &spec, 0) {
            Err(SplitsError::Spec { field: f, .. }) => assert_eq!(f, field),
            other => panic!("expected Spec({field}), got {other:?}"),
        };
        bad(
            SplitSpec {
                train: 1,
                ..small_spec()
            },
            "train",
        );
        bad(
            SplitSpec {
                extrapolation_per_side: 0,
                ..small_spec()
            },
            "extrapolation_per_side",
        );
        bad(
            SplitSpec {
                corner_train: 1,
                ..small_spec()
            },
            "corner_train",
        );
        bad(
            SplitSpec {
                corner_train: 0,
                ..small_spec()
            },
            "corner_test",
        );
        assert!(matches!(
            generate(&table, "humanoid", &small_spec(), 0),
            Err(SplitsError::UnknownFamily { .. })
        ));
        // 4*4*3*4*4 = 768 combinations of listed values exist: 800 cannot be drawn.
        let too_many = SplitSpec {
            interpolation_combinations: 800,
            max_draws_per_variant: 3,
            ..small_spec()
        };
        assert!(matches!(
            generate(&table, "hopper", &too_many, 0),
            Err(SplitsError::Exhausted {
                split: "interpolation",
                ..
            })
        ));
        // A radius so large that the one-factor points cover the cube leaves no training design.
        let wide = SplitTable::parse(
            &SHIPPED.replace("exclusion_radius = 0.10", "exclusion_radius = 0.95"),
            "t.toml",
        )
        .unwrap();
        assert!(matches!(
            generate(&wide, "hopper", &small_spec(), 0),
            Err(SplitsError::Infeasible { what: "train", .. })
        ));
    }

    #[test]
    fn topology_split_appends_one_link_to_canonical_then_one_factor_parameters() {
        let table = shipped();
        let spec = SplitSpec {
            topology: 5,
            ..small_spec()
        };
        let set = generate(&table, "swimmer", &spec, 3).unwrap();
        let without = generate(&table, "swimmer", &small_spec(), 3).unwrap();
        // The other splits are untouched, ids included.
        let others: Vec<&Variant> = set
            .variants
            .iter()
            .filter(|v| v.split != Split::Topology)
            .collect();
        assert!(others.iter().copied().eq(without.variants.iter()));
        let topo: Vec<&Variant> = set.split(Split::Topology).collect();
        assert_eq!(topo.len(), 5);
        assert!(topo.iter().all(|v| v.morphology.extra_links() == 1));
        assert_eq!(*topo[0].morphology.multipliers(), Multipliers::CANONICAL);
        // Swimmer's quantities in table order, each at its first listed value.
        let first: Vec<(Quantity, f64)> = topo[1..]
            .iter()
            .map(|v| {
                let [q] = v.morphology.changed_quantities()[..] else {
                    panic!("{} changes several quantities", v.id)
                };
                (q, v.morphology.multipliers().get(q))
            })
            .collect();
        assert_eq!(
            first,
            [
                (Quantity::LinkLength, 0.85),
                (Quantity::LinkMass, 0.85),
                (Quantity::TorsoMass, 0.90),
                (Quantity::ActuatorGear, 0.90)
            ]
        );
        // The appended link makes the canonical parameters a new id.
        let canonical = Morphology::from_multipliers(Multipliers::CANONICAL).unwrap();
        assert_ne!(topo[0].id, canonical.id("swimmer"));
        assert!(topo[0].nearest_train_distance > 0.0);
        // Asking for more than exist is an error naming the field.
        let too_many = SplitSpec {
            topology: 17,
            ..small_spec()
        };
        assert!(matches!(
            generate(&table, "swimmer", &too_many, 3),
            Err(SplitsError::Spec {
                field: "topology",
                ..
            })
        ));
        assert_eq!(crate::audit::audit(&table, &set), Ok(()));
    }

    #[test]
    fn evenly_spaced_includes_both_ends() {
        assert_eq!(evenly_spaced(0.6, 0.75, 1), [0.675]);
        assert_eq!(evenly_spaced(0.6, 0.75, 2), [0.6, 0.75]);
        let v = evenly_spaced(1.25, 1.4, 4);
        assert_eq!(v.len(), 4);
        assert_eq!((v[0], v[3]), (1.25, 1.4));
        assert!(v.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn spec_parses_from_toml_with_defaults() {
        let spec: SplitSpec = toml::from_str(
            "train = 32\ninterpolation_combinations = 16\nextrapolation_per_side = 3\n\
             extrapolation_multi_factor = 8\ncorner_train = 32\ncorner_test = 8\n",
        )
        .unwrap();
        assert_eq!(spec, SplitSpec::new(32, 16, 3, 8, 32, 8));
        assert!(toml::from_str::<SplitSpec>("train = 3\ntrain_size = 4").is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(6))]
        #[test]
        fn acceptance_holds_for_any_seed(seed in any::<u64>(), train in 4usize..24) {
            let table = shipped();
            let spec = SplitSpec { train, corner_train: train, ..small_spec() };
            let set = generate(&table, "walker2d", &spec, seed).unwrap();
            assert_eq!(crate::audit::audit(&table, &set), Ok(()));
        }
    }
}
