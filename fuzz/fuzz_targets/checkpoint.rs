//! libFuzzer target `checkpoint`: the harness is `hmaac::fuzzing::checkpoint` (src/fuzzing.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _accepted = hmaac::fuzzing::checkpoint(data);
});
