// Shared by the build scripts of every package that links tch (host-trainer, e2e-tests): embeds an
// rpath to libtorch so binaries, tests and benches run without LD_LIBRARY_PATH. LIBTORCH comes from
// .cargo/config.toml ([env], the .venv/torch link made by scripts/setup.sh) or the user's environment.
fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    let libtorch = std::env::var("LIBTORCH").unwrap_or_else(|_| {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        root.join(".venv/torch").display().to_string()
    });
    let lib = std::path::Path::new(&libtorch).join("lib");
    // Resolve the .venv/torch link so the rpath survives the link being re-made.
    let lib = std::fs::canonicalize(&lib).unwrap_or(lib);
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
}
