//! MAVLink 2 signing on the onboard's autopilot link, against a sitl that requires it (as a
//! PX4 with signing set up does), as real processes on 127.0.0.1 (free ports):
//!
//! - vehicle 0's onboard has the key in `[autopilot.signing]`: it reaches OFFBOARD and decides;
//! - vehicle 1's onboard has none: sitl drops its unsigned frames (counted as rejected), so it
//!   never gets a vehicle to fly, and the onboard drops nothing of sitl's (unsigned frames
//!   are fine to a link without a key; sitl's are signed).

mod common;

use common::{Proc, binary, field, num};
use msg::signing::SigningKey;
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn a_signed_onboard_flies_a_signed_sitl_and_an_unsigned_one_is_refused() {
    let started = Instant::now();
    let dir = std::env::temp_dir().join(format!("hmaac-signed-autopilot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let key_file = dir.join("autopilot.key");
    std::fs::write(
        &key_file,
        SigningKey::from_passphrase("signed autopilot test").to_hex(),
    )
    .unwrap();
    let offset = hmaac::ports::free_offset(&[14580, 14581, 18570, 18571, 14540, 14541, 14550])
        .expect("free ports");
    let sitl_config = dir.join("sitl.toml");
    std::fs::write(
        &sitl_config,
        format!(
            "vehicles = 2\n[signing]\nkey_file = \"{}\"\n",
            key_file.display()
        ),
    )
    .unwrap();
    let mut sitl = Proc::spawn(
        "sitl",
        Command::new(binary("sitl"))
            .args(["--config", sitl_config.to_str().unwrap(), "--speed", "4"])
            .args(["--port-offset", &offset.to_string()])
            .env("RUST_LOG", "info"),
    );
    let onboard = |i: u16, signing: &str| {
        let config = dir.join(format!("onboard{i}.toml"));
        std::fs::write(
            &config,
            format!(
                "[autopilot]\nurl = \"udpout:127.0.0.1:{}\"\n{signing}[flight]\ntakeoff_alt_m = 3.0\n",
                14580 + i + offset
            ),
        )
        .unwrap();
        Proc::spawn(
            &format!("onboard {i}"),
            Command::new(binary("onboard"))
                .args(["--config", config.to_str().unwrap()])
                .args(["--vehicle", &i.to_string(), "--pilot", "hold"])
                .env("RUST_LOG", "info,onboard::runtime=debug"),
        )
    };
    let mut signed = onboard(
        0,
        &format!(
            "[autopilot.signing]\nkey_file = \"{}\"\n",
            key_file.display()
        ),
    );
    let mut unsigned = onboard(1, "");
    assert!(
        signed
            .wait_for_line("autopilot link is signed", Duration::from_secs(20))
            .is_some(),
        "{}",
        signed.text()
    );
    let deadline = Instant::now() + Duration::from_secs(90);
    while signed.count_since(": decision ", started) < 5 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    // the unsigned one had as long to try
    for p in [&mut signed, &mut unsigned] {
        let status = p.stop();
        assert!(status.success(), "{}: {status}\n{}", p.name, p.tail(40));
    }
    let status = sitl.stop();
    assert!(status.success(), "sitl: {status}\n{}", sitl.tail(40));

    let exit = |p: &Proc| {
        p.line("onboard stopped")
            .unwrap_or_else(|| panic!("{}", p.tail(40)))
    };
    let (signed_line, unsigned_line) = (exit(&signed), exit(&unsigned));
    eprintln!("{signed_line}\n{unsigned_line}");
    assert_eq!(
        field(&signed_line, "reached_offboard"),
        Some("true"),
        "{signed_line}"
    );
    assert!(num(&signed_line, "decisions") >= 5, "{signed_line}");
    assert!(num(&signed_line, "autopilot_frames") > 0, "{signed_line}");
    assert_eq!(
        num(&signed_line, "autopilot_rejected"),
        0,
        "sitl signs every frame with the same key: {signed_line}"
    );
    assert_eq!(
        field(&unsigned_line, "reached_offboard"),
        Some("false"),
        "{unsigned_line}"
    );
    assert_eq!(num(&unsigned_line, "decisions"), 0, "{unsigned_line}");
    let sitl_line = sitl.line("sitl stopped").unwrap();
    assert!(
        num(&sitl_line, "rejected") > 0,
        "sitl drops the unsigned onboard's frames: {sitl_line}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
