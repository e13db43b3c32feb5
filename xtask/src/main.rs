//! `cargo xtask`: the causarm launcher.
//!
//! It is deliberately small and free of MuJoCo, so that it compiles on a fresh clone before the
//! MuJoCo library exists. Every command first makes sure MuJoCo 3.17.0 is installed (see
//! [`mujoco`]), then hands the real work to cargo: `cargo test --workspace`, `cargo run --release
//! -p causarm --features render -- experiment-N ...` (or `-- render RUN ...`), or `cargo bench -p
//! causarm-<crate>`.

mod egl;
mod mujoco;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(Parser)]
#[command(name = "cargo xtask", about = "causarm tasks: setup, test, experiments, benchmarks")]
struct Cli {
    #[command(subcommand)]
    command: Task,
}

#[derive(Subcommand)]
enum Task {
    /// Install the pinned MuJoCo 3.17.0 library into target/mujoco/lib (idempotent).
    Setup,
    /// Set-up, then `cargo test --workspace` (extra arguments go to cargo test).
    Test {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Experiment 1: learning kinematics (Franka Panda, motor babbling).
    #[command(name = "experiment-1", disable_help_flag = true)]
    Experiment1 {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Experiment 2: simple intuitive physics (KUKA iiwa, magnet, one cube).
    #[command(name = "experiment-2", disable_help_flag = true)]
    Experiment2 {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Experiment 3: planning (KUKA iiwa, magnet, two cubes).
    #[command(name = "experiment-3", disable_help_flag = true)]
    Experiment3 {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Draw an episode of a run into its figures/: an animated GIF and a PNG contact sheet
    /// (`causarm render RUN [--episode N] [--camera front|side|top] ...`; needs an EGL driver).
    #[command(disable_help_flag = true)]
    Render {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Run a goal you give with an experiment-3 run's policy (`causarm plan RUN --goal "obj1 on
    /// obj2" | --goal "obj1 at X,Y" [--start N]`): the outcome as JSON and the executed clip.
    #[command(disable_help_flag = true)]
    Plan {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Benchmarks: `sim`, `datagen`, `train`, `explain` (all of them when none is named).
    Bench {
        /// Which benchmarks to run.
        which: Vec<String>,
    },
}

/// Benchmark name -> the packages and bench targets it runs (each as `benches/<target>.rs` of its
/// package, harness = false; the root package `causarm` is the workspace root).
const BENCHES: &[(&str, &str, &str)] = &[
    ("sim", "causarm-sim", "sim"),
    ("datagen", "causarm-datagen", "datagen"),
    ("train", "causarm-models", "train"),
    ("train", "causarm-models", "train_tm"),
    ("explain", "causarm-explain", "explain"),
    // Knowledge extraction on experiment 2's trained FM (root crate: it needs Burn and MuJoCo).
    ("explain", "causarm", "explain_fm"),
    ("plan", "causarm-plan", "plan"),
];

fn main() {
    if let Err(err) = run() {
        eprintln!("error: {err:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let root = workspace_root();
    match cli.command {
        Task::Setup => {
            let lib = mujoco::ensure_installed(&root)?;
            println!("MuJoCo 3.17.0 ready in {}", lib.display());
            Ok(())
        }
        Task::Test { args } => {
            let lib = mujoco::ensure_installed(&root)?;
            egl::ensure_installed()?;
            // rustdoc links and runs doctests from a temporary folder, where the rpath of
            // .cargo/config.toml cannot reach target/mujoco/lib: give them the loader path.
            let path = match std::env::var_os("LD_LIBRARY_PATH") {
                Some(old) if !old.is_empty() => {
                    let mut p = lib.into_os_string();
                    p.push(":");
                    p.push(old);
                    p
                }
                _ => lib.into_os_string(),
            };
            // With the `render` feature, which is off by default: the sim crate's rendering tests
            // (pixels checked where the arm and the table project) and the clip of each smoke
            // experiment run. They need an EGL driver: `egl::ensure_installed` installs it (as root) or names it.
            let head = ["test", "--workspace", "--features", "causarm/render"];
            cargo_with_env(&root, head.into_iter().map(String::from).chain(args), &[("LD_LIBRARY_PATH", path)])
        }
        Task::Experiment1 { args } => experiment(&root, 1, args),
        Task::Experiment2 { args } => experiment(&root, 2, args),
        Task::Experiment3 { args } => experiment(&root, 3, args),
        Task::Render { args } => {
            mujoco::ensure_installed(&root)?;
            cargo(&root, RELEASE_RUN.map(String::from).into_iter().chain(["render".into()]).chain(args))
        }
        Task::Plan { args } => {
            mujoco::ensure_installed(&root)?;
            cargo(&root, RELEASE_RUN.map(String::from).into_iter().chain(["plan".into()]).chain(args))
        }
        Task::Bench { which } => {
            mujoco::ensure_installed(&root)?;
            let mut names: Vec<&str> = if which.is_empty() {
                BENCHES.iter().map(|(n, _, _)| *n).collect()
            } else {
                which.iter().map(String::as_str).collect()
            };
            names.dedup();
            for name in names {
                let targets: Vec<_> = BENCHES.iter().filter(|(n, _, _)| *n == name).collect();
                if targets.is_empty() {
                    let mut known: Vec<_> = BENCHES.iter().map(|(n, _, _)| *n).collect();
                    known.dedup();
                    bail!("unknown benchmark `{name}`; known: {}", known.join(", "));
                }
                for (_, package, bench) in targets {
                    let package_dir = match package.strip_prefix("causarm-") {
                        Some(dir) => root.join("crates").join(dir),
                        None => root.clone(),
                    };
                    if !package_dir.join("benches").join(format!("{bench}.rs")).exists() {
                        bail!("benchmark `{bench}` is not built yet (no {}/benches/{bench}.rs)", package_dir.display());
                    }
                    cargo(&root, ["bench", "-p", package, "--bench", bench].map(String::from))?;
                }
            }
            Ok(())
        }
    }
}

fn experiment(root: &Path, n: u8, args: Vec<String>) -> Result<()> {
    mujoco::ensure_installed(root)?;
    // Not `--quiet`: the first release build takes minutes and cargo's progress shows it (on
    // stderr, so `--print-config > file` stays clean).
    cargo(root, RELEASE_RUN.map(String::from).into_iter().chain([format!("experiment-{n}")]).chain(args))
}

/// `cargo run` of the causarm binary for experiments and clips: release mode, with the `render`
/// feature (a run draws a clip for its report; building needs no GL, drawing needs EGL at run
/// time and only warns without it).
const RELEASE_RUN: [&str; 7] = ["run", "--release", "-p", "causarm", "--features", "render", "--"];

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask lives in the workspace root").to_owned()
}

/// Runs cargo in the workspace root; a failure of the child is this command's failure.
fn cargo(root: &Path, args: impl IntoIterator<Item = String>) -> Result<()> {
    cargo_with_env(root, args, &[])
}

fn cargo_with_env(
    root: &Path,
    args: impl IntoIterator<Item = String>,
    env: &[(&str, std::ffi::OsString)],
) -> Result<()> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let args: Vec<String> = args.into_iter().collect();
    let status = Command::new(&cargo)
        .args(&args)
        .envs(env.iter().map(|(k, v)| (k, v)))
        .current_dir(root)
        .status()
        .with_context(|| format!("could not start `{cargo}`"))?;
    if !status.success() {
        bail!("`cargo {}` failed ({status})", args.join(" "));
    }
    Ok(())
}
