//! The system libraries the rendering tests need: EGL and Mesa's software rasteriser.
//!
//! `cargo xtask test` runs the sim crate's rendering tests, which draw offscreen through EGL. On
//! Debian (and its derivatives) that is three packages. When one is missing, the test task installs
//! them with `apt-get` if it runs as root (as CI does on a fresh machine), and otherwise stops with
//! one error naming the command to run. Elsewhere (no `dpkg-query`) nothing is checked: the
//! rendering tests themselves name what is missing.

use anyhow::{Context, Result, bail};
use std::process::Command;

/// The Debian packages EGL rendering loads at run time (checked with `LD_DEBUG`): the GL vendor
/// neutral dispatch, Mesa's EGL vendor, and Mesa's DRI drivers (the software rasteriser).
pub const PACKAGES: [&str; 3] = ["libegl1", "libegl-mesa0", "libgl1-mesa-dri"];

/// Makes sure [`PACKAGES`] are installed on a Debian system; a no-op where `dpkg-query` is absent.
pub fn ensure_installed() -> Result<()> {
    let Some(missing) = missing_packages() else { return Ok(()) };
    if missing.is_empty() {
        return Ok(());
    }
    let list = missing.join(" ");
    if !is_root() || !has("apt-get") {
        bail!(
            "the rendering tests need EGL and Mesa, and these packages are missing: {list}; \
             install them with `sudo apt-get install {list}`, then run the tests again"
        );
    }
    eprintln!("xtask: installing {list} (EGL and Mesa's software rasteriser, for the rendering tests)");
    apt(&["update", "-qq"])?;
    let mut args = vec!["install", "-y", "-qq", "--no-install-recommends"];
    args.extend(missing.iter().copied());
    apt(&args)
}

/// The packages of [`PACKAGES`] that `dpkg-query` does not report installed; `None` when there is
/// no `dpkg-query` to ask.
fn missing_packages() -> Option<Vec<&'static str>> {
    let mut missing = Vec::new();
    for package in PACKAGES {
        let out = Command::new("dpkg-query").args(["-W", "-f=${Status}", package]).output().ok()?;
        if !(out.status.success() && String::from_utf8_lossy(&out.stdout).ends_with("install ok installed")) {
            missing.push(package);
        }
    }
    Some(missing)
}

fn apt(args: &[&str]) -> Result<()> {
    let status = Command::new("apt-get")
        .args(args)
        .env("DEBIAN_FRONTEND", "noninteractive")
        .status()
        .context("running apt-get")?;
    if !status.success() {
        bail!("`apt-get {}` failed ({status})", args.join(" "));
    }
    Ok(())
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).trim() == "0")
}

fn has(program: &str) -> bool {
    Command::new("sh").args(["-c", &format!("command -v {program}")]).output().is_ok_and(|o| o.status.success())
}
