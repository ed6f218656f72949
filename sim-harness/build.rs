//! Embeds an rpath to the MuJoCo shared library so that the binary and the test executables run
//! without LD_LIBRARY_PATH. The directory comes from `MUJOCO_DYNAMIC_LINK_DIR` (set for the whole
//! workspace in `.cargo/config.toml`; filled by `scripts/setup-mujoco.sh`), the same variable that
//! mujoco-rs's own build script links against.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        // `rustc-link-arg` reaches every linked target of this package (bin, tests, examples);
        // the library itself is an rlib and is not linked here.
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
