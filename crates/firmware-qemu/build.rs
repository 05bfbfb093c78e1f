// Puts memory.x where cortex-m-rt's link.x finds it (and riscv-memory.x where riscv.ld does),
// and rebuilds when the frame changes.
fn main() {
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").unwrap());
    std::fs::write(out.join("memory.x"), include_bytes!("memory.x")).unwrap();
    // RV32 RAM: QEMU virt's at 0x8000_0000; VexRiscv as LiteX builds it caches only addresses
    // with bit 31 clear, so its board has RAM below.
    let ram = if std::env::var_os("CARGO_FEATURE_VEXRISCV").is_some() { "0x40000000" } else { "0x80000000" };
    std::fs::write(out.join("riscv-memory.x"), format!("MEMORY {{ RAM : ORIGIN = {ram}, LENGTH = 16M }}\n")).unwrap();
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=src/riscv.ld");
    println!("cargo:rerun-if-changed=../../fixtures/frames/primas-604x288-30.gray");
}
