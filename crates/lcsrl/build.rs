//! Embed an rpath to MuJoCo's shared library in this crate's binaries and tests.
//! The folder comes from `MUJOCO_DYNAMIC_LINK_DIR` (set, absolute, by .cargo/config.toml;
//! filled by scripts/setup.sh). The same file is used by every crate that links MuJoCo.
include!("../../scripts/mujoco_rpath.rs");
