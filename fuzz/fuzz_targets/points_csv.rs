//! `primas_host::hostile::points_csv` under libFuzzer: see that function for what is checked.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| primas_host::hostile::points_csv(data));
