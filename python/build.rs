//! Where the extension finds libmujoco.so.3.17.0 at run time. A cargo link argument applies only to the crate
//! that emits it, so edirl-mujoco's own rpath does not reach this cdylib; this adds, in order:
//! - `$ORIGIN/../mujoco`: site-packages/edirl/_edirl*.so next to site-packages/mujoco/, where the PyPI wheel
//!   `mujoco==3.17.0` (a dependency of the package) keeps libmujoco.so.3.17.0;
//! - the link directory itself (mujoco/.mujoco/lib of the clone), for installs without that wheel.
use std::path::PathBuf;

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let dir = std::env::var("MUJOCO_DYNAMIC_LINK_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|_| manifest.join("../mujoco/.mujoco/lib"));
    println!("cargo::rustc-link-arg-cdylib=-Wl,-rpath,$ORIGIN/../mujoco");
    println!("cargo::rustc-link-arg-cdylib=-Wl,-rpath,{}", dir.display());
}
