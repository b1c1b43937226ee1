//! Checks that the MuJoCo 3.17.0 library fetched by `scripts/setup-mujoco.sh` is present and embeds its folder as
//! an rpath, so test binaries and examples run without LD_LIBRARY_PATH. The link directory itself reaches
//! mujoco-rs's build script through `MUJOCO_DYNAMIC_LINK_DIR` in `.cargo/config.toml`.
use std::path::PathBuf;

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let dir =
        std::env::var("MUJOCO_DYNAMIC_LINK_DIR").map(PathBuf::from).unwrap_or_else(|_| manifest.join(".mujoco/lib"));
    let lib = dir.join("libmujoco.so");
    println!("cargo::rerun-if-changed={}", lib.display());
    if !lib.is_file() {
        panic!(
            "\n\nMuJoCo 3.17.0 not found: {} is missing.\nRun `scripts/setup-mujoco.sh` from the repository root \
             first (it needs only python3 with pip).\n\n",
            lib.display()
        );
    }
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
}
