//! libFuzzer target `sitl_endpoint`: the harness is `hmaac::fuzzing::sitl_endpoint` (src/fuzzing.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _accepted = hmaac::fuzzing::sitl_endpoint(data);
});
