//! The crate boundaries of ARCHITECTURE.md, checked against `cargo metadata`: each rule names a
//! package and the crates that must never appear among its (transitive, non-dev) dependencies.

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

/// (package, forbidden dependency name prefixes, why).
const RULES: &[(&str, &[&str], &str)] = &[
    (
        "causarm-layout",
        &["causarm-", "mujoco", "burn", "arrow", "parquet", "faer", "rayon"],
        "the shared vocabulary stays light",
    ),
    // Not rayon: it can appear under sim through faer's features, which cargo unifies across the
    // workspace; sim itself spawns no threads.
    (
        "causarm-sim",
        &["burn", "arrow", "parquet", "causarm-dataset", "causarm-models"],
        "sim knows nothing of ML or Parquet",
    ),
    (
        "causarm-dataset",
        &["mujoco", "burn", "causarm-sim", "causarm-models"],
        "dataset knows nothing of MuJoCo or Burn",
    ),
    ("causarm-explain", &["burn", "mujoco", "causarm-"], "explain sees models as plain weights, never Burn"),
    ("causarm-models", &["mujoco", "causarm-sim", "causarm-datagen"], "models knows nothing of MuJoCo"),
    ("causarm-datagen", &["burn", "causarm-models", "causarm-explain"], "datagen drives the simulator, never Burn"),
    ("causarm-plan", &["causarm-explain", "causarm-plot", "plotters"], "plan acts on models, never explains or draws"),
    ("causarm-plot", &["burn", "mujoco", "causarm-"], "plot draws plain data, knowing no model or simulator"),
    ("xtask", &["mujoco", "burn", "causarm-"], "xtask must build before MuJoCo is installed"),
];

/// The host's target triple, from `rustc -vV`.
fn host_triple() -> String {
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let out = Command::new(rustc).arg("-vV").output().expect("rustc runs");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    text.lines()
        .find_map(|l| l.strip_prefix("host: "))
        .unwrap_or_else(|| panic!("`rustc -vV` names no host:\n{text}"))
        .trim()
        .to_owned()
}

/// The resolved dependency graph for this machine's platform, offline. Without
/// `--filter-platform`, cargo resolves the lock file for every platform and wants crates a Linux
/// build never downloads (e.g. Android's, through chrono): a machine whose cargo cache holds only
/// what the build fetched would fail here.
fn metadata() -> serde_json::Value {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--offline", "--filter-platform", &host_triple()])
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON")
}

/// Package id -> name, and id -> ids of its normal (non-dev, non-build) dependencies.
fn graph(meta: &serde_json::Value) -> (BTreeMap<String, String>, BTreeMap<String, Vec<String>>) {
    let names = meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["id"].as_str().unwrap().to_owned(), p["name"].as_str().unwrap().to_owned()))
        .collect();
    let mut edges = BTreeMap::new();
    for node in meta["resolve"]["nodes"].as_array().unwrap() {
        let deps = node["deps"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| d["dep_kinds"].as_array().unwrap().iter().any(|k| k["kind"].is_null()))
            .map(|d| d["pkg"].as_str().unwrap().to_owned())
            .collect();
        edges.insert(node["id"].as_str().unwrap().to_owned(), deps);
    }
    (names, edges)
}

fn closure(root: &str, edges: &BTreeMap<String, Vec<String>>) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut stack = vec![root.to_owned()];
    while let Some(id) = stack.pop() {
        for dep in edges.get(&id).into_iter().flatten() {
            if seen.insert(dep.clone()) {
                stack.push(dep.clone());
            }
        }
    }
    seen
}

#[test]
fn crate_boundaries_hold() {
    let meta = metadata();
    let (names, edges) = graph(&meta);
    let mut broken = Vec::new();
    for &(package, forbidden, why) in RULES {
        let id = names.iter().find(|(_, n)| n.as_str() == package).map(|(id, _)| id.clone());
        let id = id.unwrap_or_else(|| panic!("package {package} is missing from the workspace"));
        for dep in closure(&id, &edges) {
            let name = &names[&dep];
            if forbidden.iter().any(|f| name.starts_with(f)) && name != package {
                broken.push(format!("{package} depends on {name}: {why}"));
            }
        }
    }
    assert!(broken.is_empty(), "crate boundaries broken:\n{}", broken.join("\n"));
}

#[test]
fn the_checker_sees_a_broken_rule() {
    // Guard against a checker that passes vacuously: the root package does pull in MuJoCo.
    let meta = metadata();
    let (names, edges) = graph(&meta);
    let root = names.iter().find(|(_, n)| n.as_str() == "causarm").map(|(id, _)| id.clone()).unwrap();
    assert!(closure(&root, &edges).iter().any(|d| names[d] == "mujoco-rs"));
}
