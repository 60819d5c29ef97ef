//! Beyond one machine: the benchmark as independent cells, their merge, and a Slurm script.
//!
//! A *cell* is one (family, model, seed): training on every training split of the family,
//! open-loop evaluation and planning returns. The family's *reference* rows (no-change,
//! random policy, oracle) are one more unit of work per family. Each unit writes its rows to
//! its own part file under `<out>/parts/` (atomically, headed by the hash of the profile), so
//! units can run in any order, in separate processes or on separate nodes sharing `<out>`:
//!
//! ```text
//! <out>/parts/profile.json                  the profile every part was computed with
//! <out>/parts/<family>/family.json          splits and dataset hashes (for manifest.json)
//! <out>/parts/<family>/reference.csv        no-change, random, oracle rows
//! <out>/parts/<family>/<model>/seed-<S>.csv a cell's rows
//! ```
//!
//! [`finish`] merges the parts in profile order (per family: models × seeds in profile order,
//! then the reference rows, then the normalized returns) into `metrics.csv`, `manifest.json`
//! and the report. `bench-splits` runs every unit in one process and then [`finish`]es, so a
//! cluster run and a local run of the same profile give the same `metrics.csv` byte for byte.
//!
//! Data preparation is safe to run concurrently: every MJCF, dataset and normalizer file is a
//! deterministic function of the profile, written to a process-unique temporary name and
//! renamed into place, so concurrent writers of one file write identical bytes and readers
//! never see a partial file. The Slurm script still prepares each family once first (an array
//! job the cells depend on) so that the cells do not collect the same data many times.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{BenchError, Result, ResultExt as _, bail, ensure};
use graphop_splits::{sha256_hex, write_atomic};

use super::csv::{self, Row};
use super::pipeline::{self, FamilyData};
use super::profile::{self, Profile};
use super::{Timings, report};
use super::{diagnostics, planning, references};

/// What one `bench-cell` call computes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Unit {
    /// Data preparation of the family only.
    Prepare,
    /// The family's reference rows.
    Reference,
    /// One model × seed.
    Cell {
        /// Model name.
        model: String,
        /// Training seed.
        seed: u64,
    },
}

/// The directory of the part files.
pub fn parts_dir(out: &Path) -> PathBuf {
    out.join("parts")
}

fn profile_path(out: &Path) -> PathBuf {
    parts_dir(out).join("profile.json")
}

/// The part file of a cell.
pub fn cell_part(out: &Path, family: &str, model: &str, seed: u64) -> PathBuf {
    parts_dir(out)
        .join(family)
        .join(model)
        .join(format!("seed-{seed}.csv"))
}

/// The lock file of one unit (beside its part file).
fn unit_lock(out: &Path, family: &str, unit: &Unit) -> PathBuf {
    let dir = parts_dir(out).join(family);
    match unit {
        Unit::Prepare => dir.join("prepare.lock"),
        Unit::Reference => dir.join("reference.lock"),
        Unit::Cell { model, seed } => dir.join(model).join(format!("seed-{seed}.lock")),
    }
}

/// The part file of a family's reference rows.
pub fn reference_part(out: &Path, family: &str) -> PathBuf {
    parts_dir(out).join(family).join("reference.csv")
}

fn family_part(out: &Path, family: &str) -> PathBuf {
    parts_dir(out).join(family).join("family.json")
}

/// The profile as stored next to the parts, and its hash (the key of every part).
fn profile_json(profile: &Profile) -> (String, String) {
    let mut text = serde_json::to_string_pretty(profile).expect("a profile serializes");
    text.push('\n');
    let key = sha256_hex(&text);
    (text, key)
}

/// Records `profile` as the profile of `out`'s parts. With `replace` (a whole-profile run) a
/// different stored profile is overwritten (its parts become stale and are rewritten or
/// rejected by the merge); without it (one cell of a distributed run) it is an error.
pub fn record_profile(profile: &Profile, out: &Path, replace: bool) -> Result<()> {
    let (text, _) = profile_json(profile);
    let path = profile_path(out);
    match std::fs::read_to_string(&path) {
        Ok(old) if old == text => return Ok(()),
        Ok(_) if !replace => bail!(
            "{} holds parts of another profile than `{}`: use another --out, or remove the directory",
            path.display(),
            profile.name
        ),
        _ => {}
    }
    write_atomic(&path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// Writes one part, sealed ([`csv::seal`]: `# profile=<hash> sha256=<hash of the rows>`, then
/// the rows as CSV), atomically.
pub fn write_part(path: &Path, profile: &Profile, rows: &[Row]) -> Result<()> {
    let (_, key) = profile_json(profile);
    let text = csv::seal("profile", &key, rows);
    write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

fn read_part(path: &Path, key: &str) -> Result<Option<Vec<Row>>> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(None);
    };
    match csv::unseal(&text, "profile", key) {
        Ok(body) => csv::parse(body, &path.display().to_string()).map(Some),
        Err(csv::Unsealed::OtherKey) => bail!(
            "{}: computed with another profile than parts/profile.json (rerun its unit)",
            path.display()
        ),
        Err(csv::Unsealed::Corrupted) => bail!(
            "{}: does not match its checksum (edited, truncated or corrupted): rerun its unit",
            path.display()
        ),
    }
}

/// The rows of one cell: every training split of the family, open-loop evaluation then
/// planning.
pub fn cell_rows(
    profile: &Profile,
    data: &FamilyData,
    spec: &profile::ModelSpec,
    seed: u64,
    out: &Path,
    timings: &mut Timings,
) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for training in pipeline::training_splits(&data.set) {
        let cell = pipeline::Cell {
            data,
            training,
            spec,
            seed,
        };
        rows.extend(pipeline::run_cell(profile, &cell, out, timings)?);
        rows.extend(planning::plan_cell(profile, &cell, out, timings)?);
    }
    let t0 = std::time::Instant::now();
    rows.extend(diagnostics::model_rows(profile, data, spec, seed, out)?);
    timings.add("diagnostics", t0.elapsed());
    Ok(rows)
}

/// The reference rows of a family: no-change and simulator predictions, random policy,
/// oracle.
pub fn reference_rows(
    profile: &Profile,
    data: &FamilyData,
    out: &Path,
    timings: &mut Timings,
) -> Result<Vec<Row>> {
    let t0 = std::time::Instant::now();
    let mut rows = pipeline::dataset_rows(profile, data);
    rows.extend(pipeline::no_change_rows(profile, data)?);
    rows.extend(references::rows(profile, data)?);
    timings.add("eval", t0.elapsed());
    rows.extend(planning::reference_rows(profile, data, out, timings)?);
    let t0 = std::time::Instant::now();
    rows.extend(diagnostics::family_rows(profile, data, out)?);
    timings.add("diagnostics", t0.elapsed());
    Ok(rows)
}

/// Writes the family's part of the manifest (splits, the evaluated variants with their
/// strata, dataset cache keys, MuJoCo version).
pub fn write_family_part(data: &FamilyData, out: &Path) -> Result<()> {
    let splits: serde_json::Value = serde_json::from_str(&data.manifest.to_json())?;
    let datasets: Vec<serde_json::Value> = data
        .datasets
        .variants
        .iter()
        .map(|d| serde_json::json!({"id": d.info().id, "split": d.info().split.to_string(), "cache_key": d.meta.cache_key}))
        .chain(data.datasets.pairs.iter().map(|p| {
            serde_json::json!({
                "pair": [p.meta.variants[0].id, p.meta.variants[1].id],
                "cache_key": p.meta.cache_key,
            })
        }))
        .collect();
    let mujoco = data
        .datasets
        .variants
        .first()
        .map(|d| d.meta.mujoco_version);
    let value = serde_json::json!({
        "splits": splits,
        "evaluated": data.selection,
        "datasets": datasets,
        "mujoco_version": mujoco,
    });
    let mut text = serde_json::to_string_pretty(&value)?;
    text.push('\n');
    let path = family_part(out, &data.family);
    write_atomic(&path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// Runs one unit of `profile` into `out` (data preparation first, reused from the caches).
pub fn run_unit(profile: &Profile, family: &str, unit: &Unit, out: &Path) -> Result<Timings> {
    if !profile.families.iter().any(|f| f == family) {
        bail!(
            "--family {family}: the profile `{}` has families {:?}",
            profile.name,
            profile.families
        );
    }
    let spec = match unit {
        Unit::Cell { model, seed } => {
            if !profile.seeds.contains(seed) {
                bail!(
                    "--seed {seed}: the profile `{}` has seeds {:?}",
                    profile.name,
                    profile.seeds
                );
            }
            let Some(spec) = profile.models.iter().find(|m| &m.name == model) else {
                let names: Vec<&str> = profile.models.iter().map(|m| m.name.as_str()).collect();
                bail!(
                    "--model {model}: the profile `{}` has models {names:?}",
                    profile.name
                );
            };
            Some(spec)
        }
        _ => None,
    };
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    if let Some(pid) = crate::lock::holder(&out.join(".lock")) {
        bail!(
            "{} is in use by process {pid} (a whole-profile run, lock file {}/.lock)",
            out.display(),
            out.display()
        );
    }
    let _lock = crate::lock::DirLock::acquire(
        &unit_lock(out, family, unit),
        &format!("{family} {unit:?} of {}", out.display()),
    )?;
    record_profile(profile, out, false)?;
    let cells = usize::from(matches!(unit, Unit::Cell { .. }));
    let _run = crate::progress::begin_run(crate::training_steps(profile, cells));
    let mut timings = Timings::default();
    let table = profile.split_table()?;
    let data = pipeline::prepare_family(profile, &table, family, out, &mut timings)?;
    pipeline::check_training(&data)?;
    write_family_part(&data, out)?;
    match (unit, spec) {
        (Unit::Prepare, _) => {}
        (Unit::Reference, _) => {
            let rows = reference_rows(profile, &data, out, &mut timings)?;
            write_part(&reference_part(out, family), profile, &rows)?;
        }
        (Unit::Cell { seed, .. }, Some(spec)) => {
            let rows = cell_rows(profile, &data, spec, *seed, out, &mut timings)?;
            write_part(&cell_part(out, family, &spec.name, *seed), profile, &rows)?;
        }
        (Unit::Cell { .. }, None) => unreachable!("a cell unit has a spec"),
    }
    Ok(timings)
}

/// Merged results of a parts directory.
pub struct Merged {
    /// The profile of the parts.
    pub profile: Profile,
    /// Every row, in profile order.
    pub rows: Vec<Row>,
    /// `manifest.json`'s `families` object.
    pub families: serde_json::Map<String, serde_json::Value>,
    /// The MuJoCo version the datasets were collected with.
    pub mujoco_version: serde_json::Value,
}

/// Whether `out` holds part files to merge.
pub fn has_parts(out: &Path) -> bool {
    profile_path(out).is_file()
}

/// Reads every part of `out` in profile order; fails naming every missing unit.
pub fn merge(out: &Path) -> Result<Merged> {
    let path = profile_path(out);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let profile: Profile = serde_json::from_str(&text)
        .with_context(|| format!("{}: invalid profile", path.display()))?;
    profile
        .validate()
        .with_context(|| format!("{}: invalid profile", path.display()))?;
    let key = sha256_hex(&text);
    let mut rows = Vec::new();
    let mut missing = Vec::new();
    let mut families = serde_json::Map::new();
    let mut mujoco_version = serde_json::Value::Null;
    for family in &profile.families {
        let mut family_rows = Vec::new();
        for spec in &profile.models {
            for &seed in &profile.seeds {
                match read_part(&cell_part(out, family, &spec.name, seed), &key)? {
                    Some(r) => family_rows.extend(r),
                    None => missing.push(format!(
                        "--family {family} --model {} --seed {seed}",
                        spec.name
                    )),
                }
            }
        }
        match read_part(&reference_part(out, family), &key)? {
            Some(r) => family_rows.extend(r),
            None => missing.push(format!("--family {family} --reference")),
        }
        let normalized = planning::normalized_returns(&family_rows);
        family_rows.extend(normalized);
        rows.extend(family_rows);
        let fpath = family_part(out, family);
        match std::fs::read_to_string(&fpath) {
            Ok(t) => {
                let mut v: serde_json::Value = serde_json::from_str(&t)
                    .with_context(|| format!("{}: invalid JSON", fpath.display()))?;
                if let Some(m) = v.as_object_mut().and_then(|o| o.remove("mujoco_version")) {
                    mujoco_version = m;
                }
                families.insert(family.clone(), v);
            }
            Err(_) => missing.push(format!("--family {family} --prepare")),
        }
    }
    if !missing.is_empty() {
        let mut msg = format!(
            "{}: {} unit(s) of profile `{}` have no results yet; run `cargo xtask bench-cell --profile {} --out {}` with:",
            out.display(),
            missing.len(),
            profile.name,
            profile.name,
            out.display()
        );
        for m in &missing {
            let _ = write!(msg, "\n  {m}");
        }
        return Err(BenchError::Invalid(msg));
    }
    Ok(Merged {
        profile,
        rows,
        families,
        mujoco_version,
    })
}

/// Merges the parts of `out` and writes `manifest.json`, `metrics.csv` and the report.
pub fn finish(out: &Path) -> Result<Vec<Row>> {
    let merged = merge(out)?;
    let manifest = serde_json::json!({
        "profile": merged.profile,
        "git_revision": super::git_revision(),
        "mujoco_version": merged.mujoco_version,
        "seeds": merged.profile.seeds,
        "families": merged.families,
    });
    let mut text = serde_json::to_string_pretty(&manifest)?;
    text.push('\n');
    write_atomic(&out.join("manifest.json"), text.as_bytes())?;
    write_atomic(
        &out.join("metrics.csv"),
        csv::render(&merged.rows).as_bytes(),
    )?;
    report::write(out, &merged.rows)?;
    Ok(merged.rows)
}

/// What every emitted job asks Slurm for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SlurmOptions {
    /// `--cpus-per-task` of the preparation and cell tasks (the report takes 1).
    pub cpus_per_task: usize,
    /// `--partition`, when set.
    pub partition: Option<String>,
    /// `--account`, when set.
    pub account: Option<String>,
    /// `--time` of every job, when set (else 12 h to prepare, 48 h per cell, 1 h to report).
    pub time: Option<String>,
    /// Extra `#SBATCH` lines, verbatim after `#SBATCH ` (for example `--mem=8G`).
    pub extra: Vec<String>,
    /// The checkout the jobs run in (unless `GRAPHOP_ROOT` is set when they run).
    pub root: PathBuf,
}

impl SlurmOptions {
    /// Two CPUs per task (what every profile is sized for), no partition, account or extra
    /// lines, the default times, jobs running in `root`.
    pub fn new(root: PathBuf) -> SlurmOptions {
        SlurmOptions {
            cpus_per_task: 2,
            partition: None,
            account: None,
            time: None,
            extra: Vec::new(),
            root,
        }
    }

    /// The `#SBATCH` lines of one job (`cpus`, default `time`).
    fn header(&self, cpus: usize, time: &str) -> String {
        let mut out = format!("#SBATCH --cpus-per-task={cpus}\n");
        let _ = writeln!(
            out,
            "#SBATCH --time={}",
            self.time.as_deref().unwrap_or(time)
        );
        for (flag, value) in [("partition", &self.partition), ("account", &self.account)] {
            if let Some(v) = value {
                let _ = writeln!(out, "#SBATCH --{flag}={v}");
            }
        }
        for line in &self.extra {
            let _ = writeln!(out, "#SBATCH {line}");
        }
        out
    }

    fn validate(&self) -> Result<()> {
        ensure!(
            self.cpus_per_task >= 1,
            "--cpus-per-task: must be at least 1"
        );
        let bad = |v: &str| v.is_empty() || v.contains(['\n', '\r']);
        for (flag, v) in [
            ("partition", &self.partition),
            ("account", &self.account),
            ("time", &self.time),
        ] {
            if let Some(v) = v {
                ensure!(
                    !bad(v) && !v.contains(char::is_whitespace),
                    "--{flag} `{v}`: one word expected"
                );
            }
        }
        for line in &self.extra {
            ensure!(
                !bad(line) && line.starts_with("--"),
                "--sbatch `{line}`: one `--option[=value]` expected"
            );
        }
        Ok(())
    }
}

/// The Slurm scripts of a profile: `prepare.sbatch` (array over families), `cells.sbatch`
/// (array over `cells.txt`: every family × model × seed and each family's reference unit),
/// `report.sbatch`, and `submit.sh`, which chains them with `afterok` dependencies.
pub fn emit(
    profile: &Profile,
    profile_arg: &str,
    out: &Path,
    dir: &Path,
    opts: &SlurmOptions,
) -> Result<Vec<PathBuf>> {
    opts.validate()?;
    // Slurm resolves relative paths against the submission directory: write absolute ones.
    let dir = &std::path::absolute(dir).with_context(|| format!("resolving {}", dir.display()))?;
    let cells = cell_list(profile);
    let n_cells = cells.lines().count();
    let scripts = Scripts {
        profile,
        profile_arg,
        out,
        dir,
        opts,
    };
    let files = [
        ("cells.txt", cells),
        ("prepare.sbatch", scripts.prepare()),
        ("cells.sbatch", scripts.cells(n_cells)),
        ("report.sbatch", scripts.report()),
        ("submit.sh", scripts.submit(n_cells)),
    ];
    let mut written = Vec::new();
    for (name, text) in files {
        let path = dir.join(name);
        write_atomic(&path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt as _;
        let path = dir.join("submit.sh");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755))?;
    }
    Ok(written)
}

/// `cells.txt`: one `bench-cell` argument line per family × model × seed, and one
/// reference unit per family.
fn cell_list(profile: &Profile) -> String {
    let mut cells = String::new();
    for family in &profile.families {
        for spec in &profile.models {
            for seed in &profile.seeds {
                let _ = writeln!(
                    cells,
                    "--family {family} --model {} --seed {seed}",
                    spec.name
                );
            }
        }
        let _ = writeln!(cells, "--family {family} --reference");
    }
    cells
}

/// What every script of one emission shares.
struct Scripts<'a> {
    profile: &'a Profile,
    profile_arg: &'a str,
    out: &'a Path,
    dir: &'a Path,
    opts: &'a SlurmOptions,
}

impl Scripts<'_> {
    /// The lines after the `#SBATCH` header: the log file (array tasks log to
    /// `<job name>-<array job id>_<task>.out`, the report to `<job name>-<job id>.out`),
    /// strict bash, and the checkout to run in.
    fn common(&self, log: &str) -> String {
        format!(
            "#SBATCH --output={dir}/logs/%x-{log}.out\n\
             set -euo pipefail\n\
             cd \"${{GRAPHOP_ROOT:-{root}}}\"\n",
            dir = self.dir.display(),
            root = self.opts.root.display(),
        )
    }

    /// The `bench-cell` command line with `extra` arguments.
    fn bench(&self, extra: &str) -> String {
        format!(
            "cargo xtask bench-cell --profile {} --out {} {extra}",
            self.profile_arg,
            self.out.display()
        )
    }

    /// `prepare.sbatch`: the build, then each family's splits and datasets (array task).
    fn prepare(&self) -> String {
        format!(
            "#!/bin/bash\n\
             #SBATCH --job-name=graphop-{name}-prepare\n\
             #SBATCH --array=0-{last_family}\n\
             {header}\
             {common}\
             families=({families})\n\
             cargo build --release -p xtask\n\
             {cmd}\n",
            name = self.profile.name,
            last_family = self.profile.families.len() - 1,
            header = self.opts.header(self.opts.cpus_per_task, "12:00:00"),
            common = self.common("%A_%a"),
            families = self.profile.families.join(" "),
            cmd = self.bench("--family \"${families[$SLURM_ARRAY_TASK_ID]}\" --prepare"),
        )
    }

    /// `cells.sbatch`: line `SLURM_ARRAY_TASK_ID + 1` of `cells.txt` (array of `n_cells`).
    fn cells(&self, n_cells: usize) -> String {
        format!(
            "#!/bin/bash\n\
             #SBATCH --job-name=graphop-{name}-cells\n\
             #SBATCH --array=0-{last}\n\
             {header}\
             {common}\
             line=$(sed -n \"$((SLURM_ARRAY_TASK_ID + 1))p\" {list})\n\
             {cmd}\n",
            name = self.profile.name,
            last = n_cells - 1,
            header = self.opts.header(self.opts.cpus_per_task, "48:00:00"),
            common = self.common("%A_%a"),
            list = self.dir.join("cells.txt").display(),
            cmd = self.bench("$line"),
        )
    }

    /// `report.sbatch`: the merge into `metrics.csv` and the report.
    fn report(&self) -> String {
        format!(
            "#!/bin/bash\n\
             #SBATCH --job-name=graphop-{name}-report\n\
             {header}\
             {common}\
             cargo xtask report {out}\n",
            name = self.profile.name,
            header = self.opts.header(1, "01:00:00"),
            common = self.common("%j"),
            out = self.out.display(),
        )
    }

    /// `submit.sh`: the three jobs chained by `afterok` dependencies.
    fn submit(&self, n_cells: usize) -> String {
        format!(
            "#!/bin/bash\n\
             # Submits the {name} benchmark: data preparation per family, then every cell\n\
             # ({n_cells} array tasks), then the merge into metrics.csv and the report.\n\
             set -euo pipefail\n\
             here=\"$(cd \"$(dirname \"$0\")\" && pwd)\"\n\
             mkdir -p \"$here/logs\"\n\
             prepare=$(sbatch --parsable \"$here/prepare.sbatch\")\n\
             cells=$(sbatch --parsable --dependency=afterok:$prepare \"$here/cells.sbatch\")\n\
             sbatch --dependency=afterok:$cells \"$here/report.sbatch\"\n",
            name = self.profile.name,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("graphop-slurm-{}-{name}", std::process::id()));
        if dir.exists() {
            std::fs::remove_dir_all(&dir).unwrap();
        }
        dir
    }

    fn smoke() -> Profile {
        Profile::load(&crate::test_root().join("data/profiles/smoke.toml")).unwrap()
    }

    fn row(model: &str, seed: u64, value: f64) -> Row {
        Row {
            family: "hopper".into(),
            split: "train".into(),
            variant: "v".into(),
            model: model.into(),
            seed,
            metric: "nmse".into(),
            horizon: 1,
            value,
        }
    }

    #[test]
    fn the_merge_orders_parts_by_profile_and_names_missing_and_stale_units() {
        let mut profile = smoke();
        profile.seeds = vec![3, 1];
        let out = scratch("merge");
        record_profile(&profile, &out, false).unwrap();
        std::fs::create_dir_all(parts_dir(&out).join("hopper")).unwrap();
        std::fs::write(
            family_part(&out, "hopper"),
            "{\"splits\": {}, \"mujoco_version\": 222}\n",
        )
        .unwrap();
        // Written in reverse order: the merge follows the profile, not the file system.
        let names: Vec<String> = profile.models.iter().map(|m| m.name.clone()).collect();
        for name in names.iter().rev() {
            for &seed in &[1, 3] {
                write_part(
                    &cell_part(&out, "hopper", name, seed),
                    &profile,
                    &[row(name, seed, 0.5)],
                )
                .unwrap();
            }
        }
        let err = merge(&out).err().unwrap().chain();
        assert!(err.contains("--family hopper --reference"), "{err}");
        write_part(
            &reference_part(&out, "hopper"),
            &profile,
            &[row("no-change", 3, 1.0)],
        )
        .unwrap();
        let merged = merge(&out).unwrap();
        let order: Vec<(String, u64)> = merged
            .rows
            .iter()
            .map(|r| (r.model.clone(), r.seed))
            .collect();
        let mut expected: Vec<(String, u64)> = names
            .iter()
            .flat_map(|n| [(n.clone(), 3), (n.clone(), 1)])
            .collect();
        expected.push(("no-change".into(), 3));
        assert_eq!(order, expected);
        assert_eq!(merged.mujoco_version, serde_json::json!(222));
        // Another profile in the same directory: a cell refuses, the merge flags stale parts.
        let mut other = profile.clone();
        other.seeds = vec![3];
        assert!(record_profile(&other, &out, false).is_err());
        record_profile(&other, &out, true).unwrap();
        let err = merge(&out).err().unwrap().chain();
        assert!(err.contains("another profile"), "{err}");
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn the_slurm_script_has_one_array_task_per_cell() {
        let profile = smoke();
        let dir = scratch("emit");
        let mut opts = SlurmOptions::new(PathBuf::from("/srv/checkout"));
        let files = emit(&profile, "smoke", Path::new("results/smoke"), &dir, &opts).unwrap();
        assert_eq!(files.len(), 5);
        let cells = std::fs::read_to_string(dir.join("cells.txt")).unwrap();
        let n = profile.families.len() * (profile.models.len() * profile.seeds.len() + 1);
        assert_eq!(cells.lines().count(), n);
        assert!(cells.contains("--family hopper --model graphop --seed 0"));
        let script = std::fs::read_to_string(dir.join("cells.sbatch")).unwrap();
        assert!(
            script.contains(&format!("#SBATCH --array=0-{}", n - 1)),
            "{script}"
        );
        assert!(
            script.contains("cargo xtask bench-cell --profile smoke --out results/smoke $line")
        );
        assert!(script.contains("#SBATCH --cpus-per-task=2\n"), "{script}");
        assert!(
            script.contains("cd \"${GRAPHOP_ROOT:-/srv/checkout}\""),
            "{script}"
        );
        assert!(script.contains("/logs/%x-%A_%a.out\n"), "{script}");
        let report = std::fs::read_to_string(dir.join("report.sbatch")).unwrap();
        assert!(report.contains("/logs/%x-%j.out\n"), "{report}");
        let submit = std::fs::read_to_string(dir.join("submit.sh")).unwrap();
        assert!(
            submit.contains("--dependency=afterok:$prepare")
                && submit.contains("--dependency=afterok:$cells")
        );
        // The options reach every job; the report keeps one CPU.
        opts.cpus_per_task = 4;
        opts.partition = Some("short".into());
        opts.account = Some("lab".into());
        opts.time = Some("02:00:00".into());
        opts.extra = vec!["--mem=8G".into()];
        emit(&profile, "smoke", Path::new("results/smoke"), &dir, &opts).unwrap();
        for (file, cpus) in [
            ("prepare.sbatch", 4),
            ("cells.sbatch", 4),
            ("report.sbatch", 1),
        ] {
            let text = std::fs::read_to_string(dir.join(file)).unwrap();
            for line in [
                format!("#SBATCH --cpus-per-task={cpus}\n"),
                "#SBATCH --partition=short\n".into(),
                "#SBATCH --account=lab\n".into(),
                "#SBATCH --time=02:00:00\n".into(),
                "#SBATCH --mem=8G\n".into(),
            ] {
                assert!(text.contains(&line), "{file}: no {line:?} in\n{text}");
            }
        }
        opts.extra = vec!["--mem=8G\n#SBATCH --nodes=99".into()];
        assert!(emit(&profile, "smoke", Path::new("results/smoke"), &dir, &opts).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
