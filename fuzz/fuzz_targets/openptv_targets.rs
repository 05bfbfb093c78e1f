//! `primas_host::hostile::openptv_targets` under libFuzzer: see that function for what is checked.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| primas_host::hostile::openptv_targets(data));
