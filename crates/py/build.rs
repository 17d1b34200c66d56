//! Embed an rpath to MuJoCo's shared library in the extension module, so `import lcsrl` finds
//! it with no LD_LIBRARY_PATH: this clone's `third_party/` (the same build script as the other
//! crates that link MuJoCo), or, for the standalone wheel (scripts/build_wheel.sh sets
//! `LCSRL_WHEEL_RPATH`), the folder of the `mujoco` package beside `lcsrl` in site-packages
//! (`$ORIGIN/../mujoco`, which holds the same libmujoco.so.3.17.0).
mod shared {
    include!("../../scripts/mujoco_rpath.rs");
    pub fn clone_rpath() {
        main()
    }
}

fn main() {
    println!("cargo::rerun-if-env-changed=LCSRL_WHEEL_RPATH");
    match std::env::var("LCSRL_WHEEL_RPATH") {
        Ok(r) if !r.is_empty() => println!("cargo::rustc-link-arg=-Wl,-rpath,{r}"),
        _ => shared::clone_rpath(),
    }
}
