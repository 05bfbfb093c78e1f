//! `primas_host::hostile::markerset` under libFuzzer: see that function for what is checked.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| primas_host::hostile::markerset(data));
