//! Generates the Rust bindings of `dialect/hmaac.xml` (which includes common.xml, standard.xml and
//! minimal.xml) into `$OUT_DIR` with mavlink-bindgen. Extension fields are kept
//! (`mav2-message-extensions` is on for the build-dependency).

use std::path::PathBuf;

fn main() {
    let manifest_dir = PathBuf::from(
        std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"),
    );
    let out_dir = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let dialect_dir = manifest_dir.join("dialect");
    let dialect = dialect_dir.join("hmaac.xml");

    let bindings = mavlink_bindgen::generate(
        mavlink_bindgen::XmlDefinitions::Files(vec![dialect.clone()]),
        &out_dir,
    )
    .unwrap_or_else(|err| {
        panic!(
            "generating MAVLink bindings from {}: {err}",
            dialect.display()
        )
    });
    mavlink_bindgen::format_generated_code(&bindings);
    mavlink_bindgen::emit_cargo_build_messages(&bindings);

    // bindgen only reports the top-level XML; the included files change the generated code too.
    for included in ["common.xml", "standard.xml", "minimal.xml"] {
        println!(
            "cargo:rerun-if-changed={}",
            dialect_dir.join(included).display()
        );
    }
    println!("cargo:rerun-if-changed=build.rs");
}
