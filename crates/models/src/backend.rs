//! Which Burn backend runs the models. Burn 0.22 picks the backend at run time through a
//! [`Device`]; this enum names the ones this crate was built with, so that a run's config can say
//! which one it used.

use crate::error::{Result, invalid};
pub use burn::tensor::Device;
use serde::{Deserialize, Serialize};

/// A Burn backend this crate can run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackendKind {
    /// Burn's pure-Rust CPU backend (SIMD, rayon threads: `RAYON_NUM_THREADS`). The default.
    #[default]
    Flex,
    /// Burn's ndarray CPU backend (deprecated by Burn in favour of flex); cargo feature `ndarray`.
    NdArray,
    /// wgpu (Vulkan, Metal, DX12 or WebGPU, whichever the platform has); cargo feature `wgpu`.
    Wgpu,
}

impl BackendKind {
    /// The backends compiled into this build.
    pub fn available() -> Vec<BackendKind> {
        let mut v = vec![BackendKind::Flex];
        if cfg!(feature = "ndarray") {
            v.push(BackendKind::NdArray);
        }
        if cfg!(feature = "wgpu") {
            v.push(BackendKind::Wgpu);
        }
        v
    }

    /// The device of this backend (plain, without autodiff: training adds it itself), or an error
    /// naming the cargo feature to enable.
    pub fn device(self) -> Result<Device> {
        match self {
            BackendKind::Flex => Ok(Device::flex()),
            #[cfg(feature = "ndarray")]
            BackendKind::NdArray => Ok(Device::ndarray()),
            #[cfg(feature = "wgpu")]
            BackendKind::Wgpu => Ok(Device::wgpu(Default::default())),
            #[allow(unreachable_patterns)]
            other => Err(invalid(
                "backend",
                format!(
                    "`{}` is not compiled in: build causarm-models with the cargo feature `{}`",
                    other.name(),
                    other.feature()
                ),
            )),
        }
    }

    /// The backend's name as configs spell it.
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Flex => "flex",
            BackendKind::NdArray => "nd_array",
            BackendKind::Wgpu => "wgpu",
        }
    }

    fn feature(self) -> &'static str {
        match self {
            BackendKind::Flex => "(default)",
            BackendKind::NdArray => "ndarray",
            BackendKind::Wgpu => "wgpu",
        }
    }
}

/// The default device: [`BackendKind::Flex`].
pub fn default_device() -> Device {
    Device::flex()
}

/// The number of threads the CPU backends compute with (rayon's pool; `RAYON_NUM_THREADS`).
pub fn cpu_threads() -> usize {
    rayon::current_num_threads()
}

/// Runs `f` as one job whose CPU kernels use `threads` threads (at least 1): on a worker of a
/// rayon pool of its own, so that each parallel kernel inside hands half of its work to the
/// pool's other threads and does the rest itself, instead of queueing all of it on another pool
/// and sleeping until it is done (which costs a wake-up of two threads per kernel; see the
/// issue-11 note for what that costs a training). If no pool can be made, `f` runs on the
/// current thread. Results do not depend on `threads`: the kernels sum in the same order on any
/// number of threads.
pub fn with_threads<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
    match rayon::ThreadPoolBuilder::new().num_threads(threads.max(1)).build() {
        Ok(pool) => pool.install(f),
        Err(e) => {
            tracing::warn!(error = %e, "no rayon pool of {threads} threads; running on the current thread");
            f()
        }
    }
}
