//! The split manifest: the JSON that `cargo xtask splits --json` prints and
//! `--write DIR` stores as `DIR/manifest.json`.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::error::SplitsError;
use crate::generate::SplitSet;
use crate::morphology::{Morphology, Override};
use crate::quantity::{Multipliers, Quantity};
use crate::variant::{Split, Variant};

/// The manifest of one family's split set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The family name.
    pub family: String,
    /// The exclusion radius (normalized units) of the interpolation and corner_test points.
    pub exclusion_radius: f64,
    /// Every variant.
    pub variants: Vec<ManifestVariant>,
}

/// One variant of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestVariant {
    /// The stable id.
    pub id: String,
    /// Its split.
    pub split: Split,
    /// The family-wide multipliers.
    pub multipliers: Multipliers,
    /// The overrides on named body groups.
    pub overrides: Vec<Override>,
    /// Links appended to each distal chain ([`Morphology::extra_links`]); absent when 0.
    #[serde(default, skip_serializing_if = "crate::is_zero")]
    pub extra_links: u32,
    /// The SHA-256 (hex) of the variant's MJCF text; `null` when the manifest was made without
    /// MJCF generation.
    pub mjcf_sha256: Option<String>,
    /// Normalized distance to the nearest morphology of its training split.
    pub nearest_train_distance: f64,
}

/// The lowercase hex SHA-256 of a text.
pub fn sha256_hex(text: &str) -> String {
    Sha256::digest(text.as_bytes())
        .iter()
        .fold(String::with_capacity(64), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}

impl ManifestVariant {
    fn new(v: &Variant, mjcf_sha256: Option<String>) -> ManifestVariant {
        ManifestVariant {
            id: v.id.clone(),
            split: v.split,
            multipliers: *v.morphology.multipliers(),
            overrides: v.morphology.overrides().to_vec(),
            extra_links: v.morphology.extra_links(),
            mjcf_sha256,
            nearest_train_distance: v.nearest_train_distance,
        }
    }

    /// The validated morphology, checked against the recorded id.
    pub fn morphology(&self, family: &str) -> Result<Morphology, SplitsError> {
        let m = Morphology::new(self.multipliers, self.overrides.clone())?
            .with_extra_links(self.extra_links)?;
        let id = m.id(family);
        if id != self.id {
            return Err(SplitsError::Morphology(format!(
                "recorded id {} does not match the id {id} of its multipliers and overrides",
                self.id
            )));
        }
        Ok(m)
    }
}

impl SplitSet {
    /// The manifest, with `mjcf_sha256` the SHA-256 of the text `mjcf` produces per variant
    /// (the hook through which MJCF generation is wired in).
    pub fn manifest<E>(
        &self,
        mut mjcf: impl FnMut(&Variant) -> Result<String, E>,
    ) -> Result<Manifest, E> {
        let mut variants = Vec::with_capacity(self.variants.len());
        for v in &self.variants {
            variants.push(ManifestVariant::new(v, Some(sha256_hex(&mjcf(v)?))));
        }
        Ok(Manifest {
            family: self.family.clone(),
            exclusion_radius: self.exclusion_radius,
            variants,
        })
    }

    /// The manifest without MJCF hashes (`mjcf_sha256` null).
    pub fn manifest_without_mjcf(&self) -> Manifest {
        Manifest {
            family: self.family.clone(),
            exclusion_radius: self.exclusion_radius,
            variants: self
                .variants
                .iter()
                .map(|v| ManifestVariant::new(v, None))
                .collect(),
        }
    }

    /// A plain-text table of the variants (one line each: split, id, the five multipliers,
    /// overrides, nearest training distance), headed by the per-split counts.
    pub fn render_table(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "family {}  seed {}  exclusion radius {}",
            self.family, self.seed, self.exclusion_radius
        );
        let counts: Vec<String> = Split::ALL
            .iter()
            .filter(|&&s| s != Split::Topology || self.count(s) > 0)
            .map(|&s| format!("{s} {}", self.count(s)))
            .collect();
        let _ = writeln!(out, "{}", counts.join("  "));
        let _ = write!(out, "{:<14} {:<16}", "split", "id");
        for q in Quantity::ALL {
            let _ = write!(out, " {:>13}", q.name());
        }
        let _ = writeln!(out, " {:>9}  overrides", "d_train");
        for v in &self.variants {
            let _ = write!(out, "{:<14} {:<16}", v.split.name(), v.id);
            for q in Quantity::ALL {
                let _ = write!(out, " {:>13.4}", v.morphology.multipliers().get(q));
            }
            let overrides: Vec<String> = v
                .morphology
                .overrides()
                .iter()
                .map(|o| format!("{}.{}={}", o.group.name(), o.quantity, o.value))
                .chain(
                    (v.morphology.extra_links() > 0)
                        .then(|| format!("extra_links={}", v.morphology.extra_links())),
                )
                .collect();
            let _ = writeln!(
                out,
                " {:>9.4}  {}",
                v.nearest_train_distance,
                overrides.join(" ")
            );
        }
        out
    }
}

impl Manifest {
    /// Pretty-printed JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a manifest always serializes")
    }

    /// Parses manifest JSON and checks every variant's id against its morphology.
    pub fn from_json(text: &str) -> Result<Manifest, SplitsError> {
        let manifest: Manifest = serde_json::from_str(text)?;
        for v in &manifest.variants {
            v.morphology(&manifest.family)?;
        }
        Ok(manifest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{SplitSpec, generate};
    use crate::table::tests::shipped;

    fn set() -> SplitSet {
        let spec = SplitSpec {
            lhs_restarts: 1,
            lhs_iterations_per_point: 50,
            ..SplitSpec::new(8, 4, 2, 3, 8, 4)
        };
        generate(&shipped(), "hopper", &spec, 1).unwrap()
    }

    #[test]
    fn json_has_the_issue_schema() {
        let json: serde_json::Value =
            serde_json::from_str(&set().manifest_without_mjcf().to_json()).unwrap();
        let top: Vec<&str> = json
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        assert_eq!(top, ["exclusion_radius", "family", "variants"]);
        assert_eq!(json["family"], "hopper");
        assert_eq!(json["exclusion_radius"], 0.1);
        let first = json["variants"][0].as_object().unwrap();
        let mut keys: Vec<&str> = first.keys().map(String::as_str).collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "id",
                "mjcf_sha256",
                "multipliers",
                "nearest_train_distance",
                "overrides",
                "split"
            ]
        );
        let mut mult: Vec<&str> = first["multipliers"]
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        mult.sort_unstable();
        assert_eq!(
            mult,
            [
                "actuator_gear",
                "joint_damping",
                "link_length",
                "link_mass",
                "torso_mass"
            ]
        );
        assert!(first["mjcf_sha256"].is_null());
        let composition = json["variants"]
            .as_array()
            .unwrap()
            .iter()
            .find(|v| v["split"] == "composition")
            .unwrap();
        assert_eq!(
            composition["overrides"],
            serde_json::json!([{"group": "distal", "quantity": "link_length", "value": 1.25}])
        );
    }

    #[test]
    fn round_trip_and_tamper_detection() {
        let manifest = set().manifest_without_mjcf();
        let text = manifest.to_json();
        assert_eq!(Manifest::from_json(&text).unwrap(), manifest);
        let mut tampered = manifest.clone();
        tampered.variants[0].multipliers.link_mass += 0.01;
        assert!(matches!(
            Manifest::from_json(&tampered.to_json()),
            Err(SplitsError::Morphology(_))
        ));
        assert!(matches!(
            Manifest::from_json("{\"family\": \"hopper\"}"),
            Err(SplitsError::ManifestJson(_))
        ));
    }

    #[test]
    fn topology_variants_round_trip_and_huge_link_counts_are_refused() {
        let spec = SplitSpec {
            lhs_restarts: 1,
            lhs_iterations_per_point: 50,
            topology: 2,
            ..SplitSpec::new(8, 4, 2, 3, 0, 0)
        };
        let manifest = generate(&shipped(), "swimmer", &spec, 1)
            .unwrap()
            .manifest_without_mjcf();
        let text = manifest.to_json();
        assert_eq!(text.matches("\"extra_links\": 1").count(), 2);
        assert_eq!(Manifest::from_json(&text).unwrap(), manifest);
        // A link count past the bound is refused before any model is built; one under it
        // no longer matches the recorded id.
        let mut huge = manifest.clone();
        let last = huge.variants.len() - 1;
        huge.variants[last].extra_links = 4_000_000_000;
        let err = Manifest::from_json(&huge.to_json())
            .unwrap_err()
            .to_string();
        assert!(err.contains("at most 8 links"), "{err}");
        huge.variants[last].extra_links = 2;
        let err = Manifest::from_json(&huge.to_json())
            .unwrap_err()
            .to_string();
        assert!(err.contains("does not match"), "{err}");
    }

    #[test]
    fn mjcf_hook_hashes_each_text_and_propagates_errors() {
        let s = set();
        let manifest = s
            .manifest(|v| Ok::<_, String>(format!("<mujoco model=\"{}\"/>", v.id)))
            .unwrap();
        for (m, v) in manifest.variants.iter().zip(&s.variants) {
            let expected = sha256_hex(&format!("<mujoco model=\"{}\"/>", v.id));
            assert_eq!(m.mjcf_sha256.as_deref(), Some(expected.as_str()));
        }
        let err = s.manifest(|_| Err::<String, _>("no model")).unwrap_err();
        assert_eq!(err, "no model");
        assert_eq!(
            sha256_hex("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn table_lists_every_variant() {
        let s = set();
        let text = s.render_table();
        assert_eq!(text.lines().count(), 3 + s.variants.len());
        assert!(text.contains("distal.link_length=1.25"));
        assert!(text.contains("corner_test 4"));
    }
}
