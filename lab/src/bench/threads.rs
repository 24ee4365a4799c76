//! Per-thread CPU time from `/proc` (Linux), for the benches that report a thread's share of a
//! core: the CP's event loop ([`super::cp`]) and sitl's threads ([`super::sitl`]).

use std::time::Duration;

/// This thread's id, from `/proc/thread-self` (`<pid>/task/<tid>`).
pub fn current_tid() -> Option<u32> {
    let link = std::fs::read_link("/proc/thread-self").ok()?;
    link.file_name()?.to_str()?.parse().ok()
}

/// CPU time of thread `tid` of this process so far.
pub fn thread_cpu(tid: u32) -> Option<Duration> {
    let task = format!("/proc/self/task/{tid}");
    if let Ok(text) = std::fs::read_to_string(format!("{task}/schedstat"))
        && let Some(ns) = text.split_whitespace().next().and_then(|f| f.parse().ok())
    {
        return Some(Duration::from_nanos(ns));
    }
    // utime and stime, fields 14 and 15, in clock ticks (USER_HZ, 100 on Linux)
    let text = std::fs::read_to_string(format!("{task}/stat")).ok()?;
    let after = text.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(Duration::from_millis(ticks * 10))
}

/// Page faults of thread `tid` of this process so far, `(minor, major)` (fields 10 and 12 of
/// `/proc/self/task/<tid>/stat`).
pub fn thread_faults(tid: u32) -> Option<(u64, u64)> {
    let text = std::fs::read_to_string(format!("/proc/self/task/{tid}/stat")).ok()?;
    let after = text.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    Some((fields.get(7)?.parse().ok()?, fields.get(9)?.parse().ok()?))
}

/// Context switches of thread `tid` of this process so far, `(voluntary, involuntary)` (from
/// `/proc/self/task/<tid>/status`): an involuntary one is the thread preempted while it could
/// run, by another thread or, on a VM, by the host.
pub fn thread_switches(tid: u32) -> Option<(u64, u64)> {
    let text = std::fs::read_to_string(format!("/proc/self/task/{tid}/status")).ok()?;
    let field = |name: &str| -> Option<u64> {
        text.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().parse().ok())
    };
    Some((
        field("voluntary_ctxt_switches:")?,
        field("nonvoluntary_ctxt_switches:")?,
    ))
}

/// The threads of this process whose name starts with `prefix`, as `(tid, name)`.
pub fn named(prefix: &str) -> Vec<(u32, String)> {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return Vec::new();
    };
    let mut out: Vec<(u32, String)> = dir
        .filter_map(|e| {
            let e = e.ok()?;
            let tid: u32 = e.file_name().to_str()?.parse().ok()?;
            let name = std::fs::read_to_string(e.path().join("comm")).ok()?;
            let name = name.trim_end().to_owned();
            name.starts_with(prefix).then_some((tid, name))
        })
        .collect();
    out.sort();
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn this_threads_cpu_time_is_readable_and_grows() {
        let Some(tid) = current_tid() else {
            return; // no /proc
        };
        let a = thread_cpu(tid).expect("cpu time");
        let mut x = 0u64;
        let t = Instant::now();
        while t.elapsed() < Duration::from_millis(30) {
            x = std::hint::black_box(x.wrapping_add(1));
        }
        assert!(thread_cpu(tid).expect("cpu time") > a);
    }

    #[test]
    fn touching_fresh_pages_counts_minor_faults() {
        let Some(tid) = current_tid() else {
            return; // no /proc
        };
        let (minor0, _) = thread_faults(tid).expect("faults");
        // 64 MiB of fresh pages, each touched once
        let mut v = vec![0u8; 64 << 20];
        for i in (0..v.len()).step_by(4096) {
            v[i] = 1;
        }
        std::hint::black_box(&v);
        let (minor1, _) = thread_faults(tid).expect("faults");
        assert!(minor1 > minor0, "{minor0} -> {minor1}");
    }

    #[test]
    fn this_threads_context_switches_are_readable_and_sleeping_adds_a_voluntary_one() {
        let Some(tid) = current_tid() else {
            return; // no /proc
        };
        let (v0, i0) = thread_switches(tid).expect("readable");
        std::thread::sleep(std::time::Duration::from_millis(2));
        let (v1, i1) = thread_switches(tid).expect("readable");
        assert!(v1 > v0, "a sleep is a voluntary switch");
        assert!(i1 >= i0);
    }

    #[test]
    fn named_threads_are_found_by_prefix() {
        if current_tid().is_none() {
            return; // no /proc
        }
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        let (started_tx, started) = std::sync::mpsc::channel::<()>();
        let t = std::thread::Builder::new()
            .name("bench-probe-x".into())
            .spawn(move || {
                // the new thread names itself as it starts: tell the test once it runs
                let _ = started_tx.send(());
                let _ = rx.recv();
            })
            .expect("spawn");
        started.recv().expect("started");
        let found = named("bench-probe");
        drop(tx);
        t.join().expect("join");
        assert_eq!(found.len(), 1, "{found:?}");
        assert_eq!(found[0].1, "bench-probe-x");
    }
}
