//! With the `mujoco` feature, embeds the MuJoCo library's folder as an rpath of the `edirl` binary, so it runs
//! without LD_LIBRARY_PATH (a dependency's build script cannot add link arguments to this crate's binaries).
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_some() {
        if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
            println!("cargo::rustc-link-arg-bins=-Wl,-rpath,{}", std::path::Path::new(&dir).display());
        }
    }
}
