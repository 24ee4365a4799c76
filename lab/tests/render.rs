//! `lab render` end to end: the binary runs a small episode and writes a PNG where it was told,
//! prints its one-line summary, and turns bad arguments into clear errors, never panics.

use std::path::PathBuf;
use std::process::{Command, Output};

fn lab(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(args)
        .output()
        .expect("run lab")
}

/// A fresh directory of this test process.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmaac-lab-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

#[test]
fn render_writes_a_png_and_a_summary() {
    let dir = temp_dir("render");
    let out = dir.join("episode.png");
    let result = lab(&[
        "render",
        "--seed",
        "3",
        "--layout",
        "train:2",
        "--scenario",
        "shadow_zones",
        "--agents",
        "3",
        "--steps",
        "20",
        "--out",
        out.to_str().expect("utf-8 temp path"),
    ]);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(result.status.success(), "lab render failed: {stderr}");
    let bytes = std::fs::read(&out).expect("the PNG was written");
    assert!(bytes.len() > 1_000, "{} bytes", bytes.len());
    assert_eq!(bytes[..8], PNG_SIGNATURE, "not a PNG");
    let stdout = String::from_utf8(result.stdout).expect("utf-8 stdout");
    assert_eq!(stdout.lines().count(), 1, "one summary line: {stdout}");
    for part in [
        "3 UAVs",
        "20 steps",
        "layout train:2 (shadow_zones)",
        "seed 3",
        "explored ",
        "/400 cells",
        "victims found ",
        "collisions ",
    ] {
        assert!(stdout.contains(part), "{part:?} missing from {stdout}");
    }
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn render_defaults_to_render_png_in_the_current_directory() {
    let dir = temp_dir("render-default");
    let result = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(["render", "--agents", "2", "--steps", "5"])
        .current_dir(&dir)
        .output()
        .expect("run lab");
    assert!(
        result.status.success(),
        "{}",
        String::from_utf8_lossy(&result.stderr)
    );
    let bytes = std::fs::read(dir.join("render.png")).expect("render.png was written");
    assert_eq!(bytes[..8], PNG_SIGNATURE);
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn a_bad_layout_is_a_clear_error() {
    for layout in ["val:3", "train", "train:-1", "test:x"] {
        let result = lab(&["render", "--layout", layout, "--out", "/nonexistent/x.png"]);
        assert!(!result.status.success(), "--layout {layout} succeeded");
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert!(!stderr.contains("panicked"), "{layout}: {stderr}");
        assert!(stderr.contains("--layout"), "{layout}: {stderr}");
        assert!(
            stderr.contains("train:<k>, test:<k> or validation:<k>"),
            "{layout}: {stderr}"
        );
    }
}

#[test]
fn other_bad_arguments_are_errors_not_panics() {
    for (args, expect) in [
        (&["render", "--agents", "0"][..], "--agents"),
        (&["render", "--agents", "201"], "--agents"),
        (&["render", "--steps", "0"], "--steps"),
        (&["render", "--scenario", "city"], "--scenario"),
        (
            &["render", "--steps", "2", "--out", "/nonexistent/dir/x.png"],
            "/nonexistent/dir/x.png",
        ),
    ] {
        let result = lab(args);
        assert!(!result.status.success(), "{args:?} succeeded");
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(stderr.contains(expect), "{args:?}: {stderr}");
    }
}
