//! Embeds an rpath to libtorch so binaries run without LD_LIBRARY_PATH.
//! LIBTORCH is set by the README commands (scripts/env.sh) to the venv's torch.
fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    let libtorch = std::env::var("LIBTORCH").unwrap_or_else(|_| {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let venv = root.join(".venv/lib");
        std::fs::read_dir(&venv)
            .ok()
            .and_then(|mut d| d.find_map(|e| e.ok().map(|e| e.path().join("site-packages/torch"))))
            .map(|p| p.display().to_string())
            .unwrap_or_default()
    });
    if !libtorch.is_empty() {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{libtorch}/lib");
    }
}
