//! A long run says what it is doing when its output goes to a pipe, as under Slurm or
//! `nohup` (issue #21): the smoke profile logs progress lines with a rate and the time left
//! for every training cell, says "trained" for what it trained and "reused" for nothing on a
//! first run; a second run reuses and says so, as JSON lines with `--log-format json`.

use std::path::{Path, PathBuf};
use std::process::Command;

use graphop_bench::profile::Profile;

/// Runs `cargo xtask ARGS` with its output to pipes; returns standard error.
fn xtask(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .expect("xtask runs");
    let stderr = String::from_utf8(out.stderr).expect("utf-8 log");
    assert!(out.status.success(), "xtask {args:?} failed:\n{stderr}");
    stderr
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("graphop-xtask-{}-{name}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
    dir
}

/// The value of ` key=value` in a text log line.
fn field<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    let start = line.find(&format!(" {key}="))? + key.len() + 2;
    line[start..].split(' ').next()
}

/// Whether `s` is a time left as the progress lines write it (`42s`, `3m07s`, `2h05m`).
fn is_clock(s: &str) -> bool {
    let digits = |p: &str| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit());
    match s.strip_suffix('s') {
        Some(rest) => match rest.split_once('m') {
            Some((m, sec)) => digits(m) && digits(sec),
            None => digits(rest),
        },
        None => s
            .strip_suffix('m')
            .and_then(|r| r.split_once('h'))
            .is_some_and(|(h, m)| digits(h) && digits(m)),
    }
}

#[test]
fn the_smoke_profile_says_what_it_trains_in_a_piped_log() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let profile = Profile::load(&root.join("data/profiles/smoke.toml")).unwrap();
    let dir = scratch("smoke");
    let out = dir.to_str().unwrap();
    let log = xtask(&[
        "bench-splits",
        "--profile",
        "smoke",
        "--out",
        out,
        "--progress-every",
        "1",
    ]);
    assert!(
        !log.contains('\r') && !log.contains('\x1b'),
        "no bar or colour off a terminal:\n{log}"
    );
    let mut cells = Vec::new();
    for family in &profile.families {
        for spec in &profile.models {
            for seed in &profile.seeds {
                cells.push(format!("{family}/train/{}/seed-{seed}", spec.name));
            }
        }
    }
    for label in &cells {
        let lines: Vec<&str> = log
            .lines()
            .filter(|l| l.contains(" progress: stage=train ") && field(l, "cell") == Some(label))
            .collect();
        assert!(
            lines.iter().any(|l| {
                field(l, "per_sec").and_then(|r| r.parse::<f64>().ok()) > Some(0.0)
                    && field(l, "cell_left").is_some_and(is_clock)
                    && field(l, "run_left").is_some_and(is_clock)
            }),
            "no training progress with a rate and the time left for {label}:\n{log}"
        );
        assert!(
            log.lines()
                .any(|l| l.contains(" trained ") && l.contains(&format!("label=\"{label}\""))),
            "no `trained` line for {label}:\n{log}"
        );
    }
    assert!(
        !log.contains("reused") && !log.contains("resumed"),
        "a first run reuses and resumes nothing:\n{log}"
    );

    // The cell's evaluation and planning caches gone, its finished training is reused (and
    // said to be) as a JSON object per line.
    let first = &cells[0];
    for stage in ["eval", "plan"] {
        std::fs::remove_file(dir.join(stage).join(format!("{first}.csv"))).unwrap();
    }
    let (family, model) = (&profile.families[0], &profile.models[0].name);
    let seed = profile.seeds[0].to_string();
    let json = xtask(&[
        "bench-cell",
        "--profile",
        "smoke",
        "--family",
        family,
        "--model",
        model,
        "--seed",
        &seed,
        "--out",
        out,
        "--log-format",
        "json",
    ]);
    let events: Vec<serde_json::Value> = json
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    let said = |message: &str| {
        events
            .iter()
            .any(|e| e["fields"]["message"].as_str() == Some(message))
    };
    assert!(said("training reused (finished checkpoint)"), "{json}");
    assert!(said("datasets reused (found in the cache)"), "{json}");
    assert!(!said("trained"), "{json}");
    assert!(
        events
            .iter()
            .any(|e| e["target"] == "progress" && e["fields"]["stage"] == "eval"),
        "{json}"
    );

    // `--quiet`: nothing but warnings and errors.
    let quiet = xtask(&[
        "bench-cell",
        "--profile",
        "smoke",
        "--family",
        family,
        "--prepare",
        "--out",
        out,
        "--quiet",
    ]);
    assert_eq!(quiet, "");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn clocks_are_recognized() {
    for ok in ["0s", "59s", "3m07s", "2h05m"] {
        assert!(is_clock(ok), "{ok}");
    }
    for bad in ["unknown", "s", "3m", "1h", "m07s", ""] {
        assert!(!is_clock(bad), "{bad}");
    }
}
