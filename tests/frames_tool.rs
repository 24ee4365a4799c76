//! The `hmaac-frames` tool as a real process: keygen, signed encode, decode with the right key,
//! another key, no key, and a damaged file.

use std::path::Path;
use std::process::Command;

fn tool() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hmaac-frames"))
}

fn run(cmd: &mut Command) -> Vec<serde_json::Value> {
    let out = cmd.output().expect("hmaac-frames runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("utf-8 output")
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per line"))
        .collect()
}

fn stats(lines: &[serde_json::Value]) -> &serde_json::Value {
    &lines.last().expect("a stats line")["stats"]
}

fn keygen(path: &Path) {
    let status = tool().args(["keygen", "--out"]).arg(path).status().unwrap();
    assert!(status.success());
}

#[test]
fn signed_frames_round_trip_and_wrong_keys_are_counted() {
    let dir = std::env::temp_dir().join(format!("hmaac-frames-tool-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (key, other, frames) = (
        dir.join("cp.key"),
        dir.join("other.key"),
        dir.join("frames.bin"),
    );
    keygen(&key);
    keygen(&other);
    assert!(
        !tool()
            .args(["keygen", "--out"])
            .arg(&key)
            .status()
            .unwrap()
            .success(),
        "keygen never overwrites"
    );

    let sent = run(tool()
        .args([
            "encode",
            "--count",
            "35",
            "--seed",
            "3",
            "--link-id",
            "4",
            "--key-file",
        ])
        .arg(&key)
        .arg("--out")
        .arg(&frames));
    assert_eq!(sent.len(), 35);

    let good = run(tool().args(["decode", "--key-file"]).arg(&key).arg(&frames));
    assert_eq!(stats(&good)["frames"], 35);
    for (got, want) in good.iter().zip(&sent) {
        assert_eq!(got["fields"], want["fields"]);
        assert_eq!(got["signed"], true);
        assert_eq!(got["link_id"], 4);
    }

    let forged = run(tool()
        .args(["decode", "--key-file"])
        .arg(&other)
        .arg(&frames));
    assert_eq!(stats(&forged)["forged"], 35);
    assert_eq!(stats(&forged)["frames"], 0);

    let unverified = run(tool().arg("decode").arg(&frames));
    assert_eq!(
        stats(&unverified)["frames"],
        35,
        "without a key, signatures are not checked"
    );

    let mut damaged = std::fs::read(&frames).unwrap();
    damaged[20] ^= 0x40;
    damaged.truncate(damaged.len() - 3);
    std::fs::write(&frames, &damaged).unwrap();
    let hurt = run(tool().args(["decode", "--key-file"]).arg(&key).arg(&frames));
    let s = stats(&hurt);
    assert_eq!(s["frames"], 33, "{s}");
    assert!(
        s["bad_crc"].as_u64().unwrap() >= 1 && s["truncated"].as_u64().unwrap() >= 1,
        "{s}"
    );

    let missing = tool()
        .args(["decode", "--key-file"])
        .arg(dir.join("nope.key"))
        .arg(&frames)
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope.key"));
    std::fs::remove_dir_all(&dir).unwrap();
}
