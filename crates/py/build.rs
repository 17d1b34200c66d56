//! Embed an rpath to MuJoCo's shared library in the extension module (the same build script
//! as the other crates that link MuJoCo), so `import lcsrl` finds it with no LD_LIBRARY_PATH.
include!("../../scripts/mujoco_rpath.rs");
