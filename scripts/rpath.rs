//! Build script shared by every package whose binaries or tests link libmujoco: it records the
//! library's directory as an rpath so the programs find it at run time without LD_LIBRARY_PATH.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        // Resolve the .mujoco/lib symlink so the rpath stays valid if the checkout moves.
        let dir = std::fs::canonicalize(&dir).map(|p| p.display().to_string()).unwrap_or(dir);
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
