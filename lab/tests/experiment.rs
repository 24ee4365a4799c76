//! `lab experiment all --quick` end to end: every figure's CSV and PNG, the scaling study and
//! the summary appear; every CSV has its columns and only finite numbers; a second invocation
//! on the same directory reuses every trained checkpoint.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lab-experiment-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The CSV's rows as (text columns, numbers); checks the header and that numbers are finite.
fn check_csv(path: &Path, header: &[&str], text_columns: &[usize]) -> usize {
    let csv = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = csv.lines();
    let got: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(got, header, "{}", path.display());
    let mut rows = 0;
    for line in lines {
        let fields: Vec<&str> = line.split(',').collect();
        assert_eq!(fields.len(), header.len(), "{}: {line}", path.display());
        for (i, f) in fields.iter().enumerate() {
            if text_columns.contains(&i) {
                assert!(!f.is_empty(), "{}: {line}", path.display());
            } else {
                let v: f64 = f
                    .parse()
                    .unwrap_or_else(|_| panic!("{}: {f:?} in {line}", path.display()));
                assert!(v.is_finite(), "{}: {line}", path.display());
            }
        }
        rows += 1;
    }
    assert!(rows > 0, "{}: no rows", path.display());
    rows
}

fn run(out: &Path) -> (String, f64) {
    let started = Instant::now();
    let run = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(["experiment", "all", "--quick", "--out"])
        .arg(out)
        .output()
        .expect("run lab");
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "lab experiment failed: {stderr}");
    (
        String::from_utf8_lossy(&run.stdout).into_owned(),
        started.elapsed().as_secs_f64(),
    )
}

#[test]
fn experiment_all_quick_writes_every_figure_csv_and_summary() {
    let out = temp_dir("all");
    let (stdout, seconds) = run(&out);
    eprintln!("lab experiment all --quick: {seconds:.1} s");
    assert!(stdout.contains("summary.md"), "{stdout}");
    for f in ["fig4", "fig5", "fig6", "fig7", "fig8", "scaling"] {
        let png = std::fs::read(out.join(format!("{f}.png"))).expect(f);
        assert_eq!(&png[1..4], b"PNG", "{f}.png");
        assert!(png.len() > 5_000, "{f}.png is {} bytes", png.len());
    }
    check_csv(
        &out.join("fig4.csv"),
        &[
            "agents",
            "method",
            "episode",
            "reward_mean",
            "reward_std",
            "seeds",
        ],
        &[1],
    );
    check_csv(
        &out.join("fig5.csv"),
        &[
            "loss",
            "method",
            "step",
            "explored_mean",
            "explored_std",
            "seeds",
        ],
        &[1],
    );
    check_csv(
        &out.join("fig6.csv"),
        &[
            "loss",
            "method",
            "agents",
            "explored_mean",
            "explored_std",
            "seeds",
        ],
        &[1],
    );
    check_csv(
        &out.join("fig7.csv"),
        &[
            "loss",
            "method",
            "agents",
            "collisions_uav_mean",
            "collisions_uav_std",
            "seeds",
        ],
        &[1],
    );
    check_csv(
        &out.join("fig8.csv"),
        &[
            "method",
            "agents",
            "explored_mean",
            "explored_std",
            "collisions_uav_mean",
            "collisions_uav_std",
            "seeds",
        ],
        &[0],
    );
    check_csv(
        &out.join("scaling.csv"),
        &[
            "agents",
            "method",
            "explored_mean",
            "explored_std",
            "collisions_uav_mean",
            "collisions_uav_std",
            "bytes_up_per_uav_step",
            "bytes_down_per_uav_step",
            "bytes_per_uav_step",
            "seeds",
        ],
        &[1],
    );
    // Every method of the paper's figures and the new baselines are in fig6.
    let fig6 = std::fs::read_to_string(out.join("fig6.csv")).unwrap();
    for m in [
        "hmaac",
        "maac",
        "reinforce",
        "random_walk",
        "boustrophedon",
        "frontier",
    ] {
        assert!(
            fig6.contains(&format!(",{m},")),
            "{m} missing from fig6.csv"
        );
    }
    let scaling = std::fs::read_to_string(out.join("scaling.csv")).unwrap();
    assert!(scaling.contains(",hmaac_set,") && scaling.contains(",maac,"));
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("| method |"), "{summary}");
    assert!(
        summary.contains("the ordering holds") || summary.contains("the ordering does NOT hold"),
        "{summary}"
    );
    assert!(out.join("runs").is_dir());

    // A second run reuses every checkpoint and trains nothing.
    let (again, _) = run(&out);
    assert!(again.contains(" 0 trainings run"), "{again}");
    std::fs::remove_dir_all(&out).unwrap();
}

/// `lab experiment ARGS` in `dir`, its stdout.
fn lab(args: &[&str], out: &Path) -> String {
    let run = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("run lab");
    assert!(
        run.status.success(),
        "lab {args:?} failed: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    String::from_utf8_lossy(&run.stdout).into_owned()
}

/// Issue 15, item 4: the plan's trainings as one command a line (`--emit-jobs`), run by GNU
/// parallel two at a time into a shared cache, then the same invocation without the flag
/// trains nothing and draws figures byte-identical to a serial run's.
#[test]
fn jobs_run_by_gnu_parallel_give_the_serial_runs_figures() {
    let serial = temp_dir("serial");
    let cluster = temp_dir("cluster");
    lab(&["experiment", "all", "--quick"], &serial);
    std::fs::create_dir_all(&cluster).unwrap();
    let jobs = cluster.join("jobs.txt");
    let said = lab(
        &[
            "experiment",
            "all",
            "--quick",
            "--emit-jobs",
            jobs.to_str().unwrap(),
        ],
        &cluster,
    );
    let lines: Vec<String> = std::fs::read_to_string(&jobs)
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect();
    assert!(
        said.contains(&format!("{} trainings written", lines.len())),
        "{said}"
    );
    assert!(!cluster.join("runs").exists(), "--emit-jobs trains nothing");
    for (k, line) in lines.iter().enumerate() {
        assert!(line.ends_with(&format!(" --job {k}")), "{line}");
        assert!(
            line.contains(&format!(" --out {}", cluster.display())),
            "{line}"
        );
    }
    let parallel = Command::new("parallel").arg("--version").output();
    let ran = if parallel.is_ok_and(|o| o.status.success()) {
        Command::new("parallel")
            .args(["-j", "2", "--halt", "now,fail=1", "--arg-file"])
            .arg(&jobs)
            .output()
            .expect("run parallel")
    } else {
        eprintln!("GNU parallel is not installed: the jobs run one after another with sh");
        Command::new("sh").arg(&jobs).output().expect("run sh")
    };
    assert!(
        ran.status.success(),
        "the jobs failed: {}",
        String::from_utf8_lossy(&ran.stderr)
    );
    let trained = String::from_utf8_lossy(&ran.stdout);
    assert_eq!(
        trained.matches("experiment job ").count(),
        lines.len(),
        "{trained}"
    );
    let last = lab(&["experiment", "all", "--quick"], &cluster);
    assert!(
        last.contains(&format!("0 trainings run, {} reused", lines.len())),
        "{last}"
    );
    for f in ["fig4", "fig5", "fig6", "fig7", "fig8", "scaling"] {
        for ext in ["csv", "png"] {
            let name = format!("{f}.{ext}");
            assert!(
                std::fs::read(serial.join(&name)).unwrap()
                    == std::fs::read(cluster.join(&name)).unwrap(),
                "{name} differs between the serial and the parallel run"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&serial);
    let _ = std::fs::remove_dir_all(&cluster);
}
