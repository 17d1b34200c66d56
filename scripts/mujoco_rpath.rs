// Shared body of the build scripts of the crates whose binaries or tests link MuJoCo
// (`include!`d by crates/{trifinger,learn,lcsrl,py}/build.rs). A `cargo::rustc-link-arg` only
// reaches the final artifacts of the package that prints it, so each such package prints it.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let dir = match std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        Ok(d) => std::path::PathBuf::from(d),
        // Fallback: the repository's own folder (the same path .cargo/config.toml sets).
        Err(_) => std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../third_party/mujoco-3.17.0/lib"),
    };
    let dir = dir.canonicalize().unwrap_or(dir);
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
}
