//! libFuzzer target `frame_decoder`: the harness is `hmaac::fuzzing::frame_decoder` (src/fuzzing.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _accepted = hmaac::fuzzing::frame_decoder(data);
});
