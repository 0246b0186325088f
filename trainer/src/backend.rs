//! The burn backend the trainer runs on, chosen at build time by cargo feature: `wgpu` (GPU), else
//! `ndarray` (burn's deprecated ndarray CPU backend), else the default pure-Rust `flex` CPU backend.
//! Every burn tensor of this crate lives on [`device`].

use burn::prelude::Device;

/// Name of the selected backend (recorded in model metadata and printed by `parity`).
pub const NAME: &str = if cfg!(feature = "wgpu") {
    "wgpu"
} else if cfg!(feature = "ndarray") {
    "ndarray"
} else {
    "flex"
};

/// The device of the selected backend (without autodiff; training adds it).
pub fn device() -> Device {
    #[cfg(feature = "wgpu")]
    return Device::wgpu(burn::tensor::DeviceKind::DefaultDevice);
    #[cfg(all(feature = "ndarray", not(feature = "wgpu")))]
    #[allow(deprecated)] // opt-in comparison backend; flex is the default
    return Device::ndarray();
    #[cfg(not(any(feature = "wgpu", feature = "ndarray")))]
    Device::flex()
}
