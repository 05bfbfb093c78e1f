// Puts memory.x where cortex-m-rt's link.x finds it, and rebuilds when the frame changes.
fn main() {
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").unwrap());
    std::fs::write(out.join("memory.x"), include_bytes!("memory.x")).unwrap();
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=src/riscv.ld");
    println!("cargo:rerun-if-changed=../../fixtures/frames/primas-604x288-30.gray");
}
