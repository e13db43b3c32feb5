//! Installs the pinned MuJoCo 3.17.0 shared library that mujoco-rs 7 binds.
//!
//! Debian packages only MuJoCo 2.2.2, so the official build is taken from the `mujoco==3.17.0`
//! wheel on PyPI (which ships `libmujoco.so.3.17.0`). The wheel and the library inside it are
//! checked against pinned sha256 sums; the library is unpacked into `target/mujoco/lib`, which
//! `.cargo/config.toml` names as `MUJOCO_DYNAMIC_LINK_DIR` and which the rpath of every binary
//! points to. The directory appears by an atomic rename, so an interrupted set-up leaves nothing
//! half-installed.
//!
//! A MuJoCo 3.17.0 the user already has is respected: a `MUJOCO_DYNAMIC_LINK_DIR` of their own
//! (set in the environment, which cargo's `[env]` never overrides), or one that pkg-config finds.
//! Either way `target/mujoco/lib` then holds links to it, so that binaries still find it at run time.

use anyhow::{Context, Result, bail};
use sha2::{Digest, Sha256};
use std::fs;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The MuJoCo version mujoco-rs 7.0.0 binds.
pub const VERSION: &str = "3.17.0";
const WHEEL_FILE: &str = "mujoco-3.17.0-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl";
const WHEEL_SHA256: &str = "d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874";
const LIB_IN_WHEEL: &str = "mujoco/libmujoco.so.3.17.0";
const LIB_FILE: &str = "libmujoco.so.3.17.0";
const LIB_SHA256: &str = "23496b023ee80fb61ab71167e94bc649f9941710fde96b18bb8204fb332523ad";
/// The name the linker looks for (`-l mujoco`).
const LINK_NAME: &str = "libmujoco.so";

/// Makes sure MuJoCo 3.17.0 can be linked and loaded; returns the directory mujoco-rs links from.
pub fn ensure_installed(root: &Path) -> Result<PathBuf> {
    let ours = root.join("target").join("mujoco").join("lib");

    if let Some(theirs) = users_own_dir(&ours) {
        let lib = theirs.join(LINK_NAME);
        if !lib.exists() {
            bail!(
                "MUJOCO_DYNAMIC_LINK_DIR is set to {} but it holds no {LINK_NAME}; point it at the lib/ \
                 folder of a MuJoCo {VERSION} build, or unset it to let `cargo xtask setup` install one",
                theirs.display()
            );
        }
        link_into(&ours, &theirs)?;
        return Ok(theirs);
    }

    if installed_here(&ours)? {
        return Ok(ours);
    }

    if let Some(libdir) = pkg_config_libdir() {
        eprintln!("xtask: using MuJoCo {VERSION} found by pkg-config in {}", libdir.display());
        link_into(&ours, &libdir)?;
        return Ok(ours);
    }

    install_from_wheel(root, &ours)?;
    Ok(ours)
}

/// The user's own `MUJOCO_DYNAMIC_LINK_DIR`, if it is not the one `.cargo/config.toml` sets.
fn users_own_dir(ours: &Path) -> Option<PathBuf> {
    let dir = PathBuf::from(std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR")?);
    let same = dir == ours || (dir.canonicalize().ok().zip(ours.canonicalize().ok())).is_some_and(|(a, b)| a == b);
    (!same).then_some(dir)
}

/// Whether `dir` already holds a usable library: ours (checksum verified) or links to the user's.
fn installed_here(dir: &Path) -> Result<bool> {
    let lib = dir.join(LIB_FILE);
    if !lib.exists() || !dir.join(LINK_NAME).exists() {
        return Ok(false);
    }
    if fs::symlink_metadata(&lib)?.file_type().is_symlink() {
        // Links made for a pkg-config or user installation: trust them while they resolve.
        return Ok(lib.canonicalize().is_ok());
    }
    Ok(sha256_file(&lib)? == LIB_SHA256)
}

fn pkg_config_libdir() -> Option<PathBuf> {
    let ok = Command::new("pkg-config")
        .args([&format!("--exact-version={VERSION}"), "mujoco"])
        .output()
        .ok()?
        .status
        .success();
    if !ok {
        return None;
    }
    let out = Command::new("pkg-config").args(["--variable=libdir", "mujoco"]).output().ok()?;
    let dir = PathBuf::from(String::from_utf8(out.stdout).ok()?.trim());
    dir.join(LINK_NAME).exists().then_some(dir)
}

/// Fills `ours` with links to the library in `theirs`, so the rpath of our binaries finds it.
fn link_into(ours: &Path, theirs: &Path) -> Result<()> {
    let target = [LIB_FILE, LINK_NAME].iter().map(|n| theirs.join(n)).find(|p| p.exists()).expect("checked by caller");
    let target = target.canonicalize().with_context(|| format!("cannot resolve {}", target.display()))?;
    let staging = staging_dir(ours)?;
    for name in [LIB_FILE, LINK_NAME] {
        std::os::unix::fs::symlink(&target, staging.join(name))
            .with_context(|| format!("cannot link {} into {}", target.display(), staging.display()))?;
    }
    publish(&staging, ours)
}

fn install_from_wheel(root: &Path, ours: &Path) -> Result<()> {
    if !(cfg!(target_os = "linux") && cfg!(target_arch = "x86_64")) {
        bail!(
            "the automatic MuJoCo install covers Linux x86-64 only; install MuJoCo {VERSION} yourself and \
             set MUJOCO_DYNAMIC_LINK_DIR to its lib/ folder"
        );
    }
    let download = root.join("target").join("mujoco").join("download");
    let wheel = download.join(WHEEL_FILE);
    if !(wheel.exists() && sha256_file(&wheel)? == WHEEL_SHA256) {
        fetch_wheel(&download)?;
    }
    let wheel_sum = sha256_file(&wheel)?;
    if wheel_sum != WHEEL_SHA256 {
        let _ = fs::remove_file(&wheel);
        bail!(
            "checksum mismatch for {WHEEL_FILE}: expected sha256 {WHEEL_SHA256}, got {wheel_sum}. The file \
             was deleted; the package index may have served another build. Rerun `cargo xtask setup`; if it \
             persists, install MuJoCo {VERSION} yourself and set MUJOCO_DYNAMIC_LINK_DIR"
        );
    }

    let bytes = read_from_wheel(&wheel, LIB_IN_WHEEL)?;
    let lib_sum = hex(&Sha256::digest(&bytes));
    if lib_sum != LIB_SHA256 {
        bail!("checksum mismatch for {LIB_IN_WHEEL} inside the wheel: expected sha256 {LIB_SHA256}, got {lib_sum}");
    }
    let staging = staging_dir(ours)?;
    fs::write(staging.join(LIB_FILE), &bytes).context("cannot write the MuJoCo library")?;
    std::os::unix::fs::symlink(LIB_FILE, staging.join(LINK_NAME)).context("cannot create libmujoco.so link")?;
    publish(&staging, ours)?;
    eprintln!("xtask: installed MuJoCo {VERSION} into {}", ours.display());
    Ok(())
}

/// Downloads the pinned wheel with pip into `download` (pip's own cache makes a repeat cheap).
fn fetch_wheel(download: &Path) -> Result<()> {
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let has_pip = Command::new(&python).args(["-m", "pip", "--version"]).output().is_ok_and(|o| o.status.success());
    if !has_pip {
        bail!(
            "`{python} -m pip` is not available. MuJoCo {VERSION} is downloaded once from PyPI with pip: install \
             python3 and pip (Debian: `apt-get install python3-pip`), or set PYTHON to an interpreter that has \
             pip, or install MuJoCo {VERSION} yourself and set MUJOCO_DYNAMIC_LINK_DIR to its lib/ folder"
        );
    }
    fs::create_dir_all(download).with_context(|| format!("cannot create {}", download.display()))?;
    eprintln!("xtask: downloading mujoco=={VERSION} from PyPI with pip (once)...");
    let out = Command::new(&python)
        .args(["-m", "pip", "download", "--no-deps", "--only-binary=:all:", "--python-version", "3.11"])
        .args(["--platform", "manylinux_2_28_x86_64", "--disable-pip-version-check", "--quiet"])
        .arg(format!("mujoco=={VERSION}"))
        .arg("-d")
        .arg(download)
        .output()
        .with_context(|| format!("could not run {python} -m pip"))?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let tail: Vec<&str> = stderr.lines().rev().take(6).collect::<Vec<_>>().into_iter().rev().collect();
        bail!(
            "pip could not download mujoco=={VERSION} (is the network or the package index reachable?):\n  {}\n\
             Retry when PyPI is reachable, or install MuJoCo {VERSION} yourself and set MUJOCO_DYNAMIC_LINK_DIR",
            tail.join("\n  ")
        );
    }
    if !download.join(WHEEL_FILE).exists() {
        bail!("pip reported success but {WHEEL_FILE} is not in {}", download.display());
    }
    Ok(())
}

fn read_from_wheel(wheel: &Path, member: &str) -> Result<Vec<u8>> {
    let file = fs::File::open(wheel).with_context(|| format!("cannot open {}", wheel.display()))?;
    let mut archive =
        zip::ZipArchive::new(file).with_context(|| format!("{} is not a valid wheel", wheel.display()))?;
    let mut entry = archive.by_name(member).with_context(|| format!("{member} is missing from {}", wheel.display()))?;
    let mut bytes = Vec::with_capacity(entry.size() as usize);
    entry.read_to_end(&mut bytes).with_context(|| format!("cannot unpack {member}"))?;
    Ok(bytes)
}

/// A fresh sibling directory of `final_dir` to build the installation in.
fn staging_dir(final_dir: &Path) -> Result<PathBuf> {
    let parent = final_dir.parent().expect("lib dir has a parent");
    fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
    let staging = parent.join(format!("lib.partial-{}", std::process::id()));
    if staging.exists() {
        fs::remove_dir_all(&staging)?;
    }
    fs::create_dir(&staging).with_context(|| format!("cannot create {}", staging.display()))?;
    Ok(staging)
}

/// Moves a finished staging directory into place; the old one, if any, goes first.
fn publish(staging: &Path, final_dir: &Path) -> Result<()> {
    if final_dir.exists() {
        fs::remove_dir_all(final_dir).with_context(|| format!("cannot replace {}", final_dir.display()))?;
    }
    fs::rename(staging, final_dir).with_context(|| format!("cannot move the library into {}", final_dir.display()))
}

fn sha256_file(path: &Path) -> Result<String> {
    let mut file = fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut hasher = Sha256::new();
    std::io::copy(&mut file, &mut hasher)?;
    Ok(hex(&hasher.finalize()))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_corrupt_install_is_not_taken_for_a_good_one() {
        let dir = tempfile::tempdir().unwrap();
        let lib = dir.path().join("lib");
        fs::create_dir_all(&lib).unwrap();
        assert!(!installed_here(&lib).unwrap(), "empty dir");
        fs::write(lib.join(LIB_FILE), b"not a library").unwrap();
        std::os::unix::fs::symlink(LIB_FILE, lib.join(LINK_NAME)).unwrap();
        assert!(!installed_here(&lib).unwrap(), "wrong checksum must not pass");
    }

    #[test]
    fn publish_replaces_atomically() {
        let dir = tempfile::tempdir().unwrap();
        let fin = dir.path().join("lib");
        fs::create_dir_all(&fin).unwrap();
        fs::write(fin.join("old"), b"x").unwrap();
        let staging = staging_dir(&fin).unwrap();
        fs::write(staging.join("new"), b"y").unwrap();
        publish(&staging, &fin).unwrap();
        assert!(fin.join("new").exists() && !fin.join("old").exists() && !staging.exists());
    }

    #[test]
    fn hex_is_lower_case_sha256() {
        assert_eq!(hex(&Sha256::digest(b"abc")), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    }
}
