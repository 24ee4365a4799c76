//! libFuzzer target `typed_messages`: the harness is `hmaac::fuzzing::typed_messages` (src/fuzzing.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _accepted = hmaac::fuzzing::typed_messages(data);
});
