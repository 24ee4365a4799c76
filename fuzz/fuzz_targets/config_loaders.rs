//! libFuzzer target `config_loaders`: the harness is `hmaac::fuzzing::config_loaders` (src/fuzzing.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _accepted = hmaac::fuzzing::config_loaders(data);
});
