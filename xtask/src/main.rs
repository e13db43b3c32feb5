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
    /// The Ray driver's tests (python/tests): a virtual environment with Ray in target/ray-venv,
    /// then experiment 2's smoke preset through a local Ray cluster against the local run.
    #[command(name = "test-ray")]
    TestRay,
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
        Task::TestRay => test_ray(&root),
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
    let (ray, args) = ray_address(args)?;
    if let Some(address) = ray {
        return experiment_on_ray(root, n, &address, args);
    }
    // Not `--quiet`: the first release build takes minutes and cargo's progress shows it (on
    // stderr, so `--print-config > file` stays clean).
    cargo(root, RELEASE_RUN.map(String::from).into_iter().chain([format!("experiment-{n}")]).chain(args))
}

/// Takes `--ray ADDRESS` (or `--ray=ADDRESS`) out of an experiment's arguments.
fn ray_address(args: Vec<String>) -> Result<(Option<String>, Vec<String>)> {
    let mut rest = Vec::new();
    let mut address = None;
    let mut it = args.into_iter();
    while let Some(a) = it.next() {
        if a == "--ray" {
            address = Some(it.next().context("--ray needs an address: `local`, `auto` or ray://HOST:PORT")?);
        } else if let Some(v) = a.strip_prefix("--ray=") {
            address = Some(v.to_owned());
        } else {
            rest.push(a);
        }
    }
    Ok((address, rest))
}

/// `cargo xtask experiment-N --ray ADDRESS [args]`: the run's job graph (`causarm jobs`), then the
/// Ray driver of `python/` on it (`local`: a Ray cluster of this machine started by the driver).
/// The driver runs in `target/ray-venv` ([`ray_venv`]), or in `$CAUSARM_PYTHON` when set (a
/// Python that has `pip install ./python` done, as the cluster's nodes need).
fn experiment_on_ray(root: &Path, n: u8, address: &str, args: Vec<String>) -> Result<()> {
    cargo(root, ["build", "--release", "-p", "causarm", "--features", "render"].map(String::from))?;
    let bin = root.join("target/release/causarm");
    let out = Command::new(&bin)
        .arg("jobs")
        .arg(format!("experiment-{n}"))
        .args(&args)
        .output()
        .with_context(|| format!("could not start {}", bin.display()))?;
    let text = String::from_utf8_lossy(&out.stdout);
    print!("{text}");
    if !out.status.success() {
        bail!("`causarm jobs` failed: {}", String::from_utf8_lossy(&out.stderr).trim());
    }
    let run_dir = text.lines().last().context("`causarm jobs` printed no run directory")?.trim().to_owned();
    let python = match std::env::var_os("CAUSARM_PYTHON") {
        Some(p) => PathBuf::from(p),
        None => ray_venv(root)?,
    };
    let mut driver = Command::new(&python);
    driver.args(["-m", "causarm_ray", &run_dir, "--causarm"]).arg(&bin).env("PYTHONPATH", python_path(root));
    if address != "local" {
        driver.args(["--address", address]);
    }
    let status = driver.status().with_context(|| format!("could not start `{}`", python.display()))?;
    if !status.success() {
        bail!("the Ray driver failed ({status})");
    }
    Ok(())
}

/// The Python of `target/ray-venv`, a virtual environment with the driver of `python/` and Ray
/// installed (made, or brought up to date, by `pip install ./python`).
fn ray_venv(root: &Path) -> Result<PathBuf> {
    let venv = root.join("target/ray-venv");
    let python = venv.join("bin/python");
    if !python.exists() {
        run_status(Command::new("python3").args(["-m", "venv"]).arg(&venv), "python3 -m venv")?;
    }
    let pip = ["-m", "pip", "install", "--quiet", "--disable-pip-version-check"];
    run_status(Command::new(&python).args(pip).arg(root.join("python")), "pip install ./python (Ray)")?;
    Ok(python)
}

/// Runs a command; a failure to start or a non-zero exit is an error naming `what`.
fn run_status(cmd: &mut Command, what: &str) -> Result<()> {
    let status = cmd.status().with_context(|| format!("could not start {what}"))?;
    if !status.success() {
        bail!("{what} failed ({status})");
    }
    Ok(())
}

/// `python/` before any `PYTHONPATH` already set, so the driver runs from the checkout.
fn python_path(root: &Path) -> std::ffi::OsString {
    let mut p = root.join("python").into_os_string();
    if let Some(old) = std::env::var_os("PYTHONPATH").filter(|o| !o.is_empty()) {
        p.push(":");
        p.push(old);
    }
    p
}

/// `cargo xtask test-ray`: Ray in `target/ray-venv` ([`ray_venv`]), the causarm binary, then the
/// driver's tests with that binary.
fn test_ray(root: &Path) -> Result<()> {
    mujoco::ensure_installed(root)?;
    let python = ray_venv(root)?;
    // The binary as `cargo xtask test` builds it (the same features, unified with the tests'), so
    // that after the tests nothing is compiled again.
    cargo(root, ["test", "--workspace", "--features", "causarm/render", "--no-run"].map(String::from))?;
    let mut tests = Command::new(&python);
    tests
        .args(["-m", "unittest", "discover", "-v", "-s"])
        .arg(root.join("python/tests"))
        .env("CAUSARM_BIN", root.join("target/debug/causarm"))
        .env("PYTHONPATH", python_path(root))
        .current_dir(root);
    run_status(&mut tests, "the Ray driver's tests")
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
