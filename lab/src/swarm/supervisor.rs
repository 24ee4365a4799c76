//! The child processes of `lab swarm`: each spawned in its own process group (so a Ctrl-C at the
//! terminal reaches lab alone, and lab decides the order of the shutdown), its stderr copied to
//! a log file with the last lines kept in memory for error messages, watched for an early exit,
//! and stopped with SIGTERM to its group, a wait with a timeout, and SIGKILL as the last resort.
//! Dropping the [`Supervisor`] stops (and reaps) every child still running, so no error path
//! leaves one behind.
//!
//! [`watch_interrupts`] turns SIGINT/SIGTERM of lab itself into a flag the caller polls.
//!
//! A lab killed with SIGKILL runs no code, so it cannot stop its children; on Linux the kernel
//! does it instead. Every child is started with `PR_SET_PDEATHSIG` = SIGTERM (set in `pre_exec`,
//! between fork and exec, and kept across exec), so it gets SIGTERM, and shuts down cleanly, as
//! soon as its parent goes. The kernel sends that signal when the *thread* that forked the child
//! exits, not the process, so children are forked by one spawner thread the supervisor owns and
//! ends only after every child is reaped (a caller's short-lived thread would take its children
//! with it). If lab dies between the fork and the `prctl`, the child sees a different parent
//! and does not start. Elsewhere there is no such guarantee.

use std::collections::VecDeque;
use std::ffi::OsString;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use nix::sys::signal::{Signal, killpg};
use nix::unistd::Pid;

/// Lines of each child's stderr kept in memory.
pub const TAIL_LINES: usize = 2000;
/// How often children are polled.
pub const POLL: Duration = Duration::from_millis(50);

/// A child to start.
#[derive(Debug, Clone, PartialEq)]
pub struct ChildSpec {
    /// Name in messages and the log file name (`sitl`, `groundstation`, `onboard-0`).
    pub name: String,
    /// The executable.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<OsString>,
    /// Extra environment.
    pub env: Vec<(String, String)>,
    /// Where its stderr is copied.
    pub log: PathBuf,
}

/// How a child ended.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ChildExit {
    /// Its name.
    pub name: String,
    /// Its process id (and process group id).
    pub pid: u32,
    /// `exit 0`, `exit 1`, `signal 9`, ...
    pub exit: String,
    /// It exited by itself with status 0, or after lab's SIGTERM.
    pub clean: bool,
    /// It had to be SIGKILLed.
    pub killed: bool,
}

#[derive(Debug)]
struct Supervised {
    name: String,
    pid: u32,
    child: Child,
    tail: Arc<Mutex<VecDeque<String>>>,
    reader: Option<std::thread::JoinHandle<()>>,
    status: Option<ExitStatus>,
    terminated: bool,
    killed: bool,
}

/// Every child of one run; see the module docs.
#[derive(Debug, Default)]
pub struct Supervisor {
    children: Vec<Supervised>,
    /// Declared last: dropped after [`Supervisor`]'s `Drop` has reaped every child.
    spawner: Option<Spawner>,
}

/// One request to the spawner thread: the command and where to send the child.
type SpawnRequest = (Command, std::sync::mpsc::Sender<std::io::Result<Child>>);

/// The thread that forks every child of a [`Supervisor`] (see the module docs for why): it
/// lives until the supervisor drops its sender.
#[derive(Debug)]
struct Spawner {
    requests: Option<std::sync::mpsc::Sender<SpawnRequest>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Spawner {
    fn start() -> Result<Self> {
        let (tx, rx) = std::sync::mpsc::channel::<SpawnRequest>();
        let thread = std::thread::Builder::new()
            .name("lab-spawner".into())
            .spawn(move || {
                for (mut cmd, reply) in rx {
                    let _ = reply.send(cmd.spawn());
                }
            })
            .context("starting the spawner thread")?;
        Ok(Self {
            requests: Some(tx),
            thread: Some(thread),
        })
    }

    fn spawn(&self, cmd: Command) -> std::io::Result<Child> {
        let gone = || std::io::Error::other("the spawner thread is gone");
        let (tx, rx) = std::sync::mpsc::channel();
        self.requests
            .as_ref()
            .ok_or_else(gone)?
            .send((cmd, tx))
            .map_err(|_| gone())?;
        rx.recv().map_err(|_| gone())?
    }
}

impl Drop for Spawner {
    fn drop(&mut self) {
        self.requests = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Makes `cmd`'s child get SIGTERM when the thread that forks it exits (Linux); see the module
/// docs.
#[cfg(target_os = "linux")]
#[allow(unsafe_code)] // `pre_exec` is unsafe: the one way to run code between fork and exec
fn die_with_parent(cmd: &mut Command) {
    let parent = std::process::id();
    // SAFETY: the closure runs in the forked child before exec and calls only the
    // async-signal-safe `prctl` and `getppid`, allocating nothing.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                libc::SIGTERM as libc::c_ulong,
                0,
                0,
                0,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            // lab died before the prctl took effect: nobody would stop this child
            if u32::try_from(libc::getppid()).ok() != Some(parent) {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
}

#[cfg(not(target_os = "linux"))]
fn die_with_parent(_cmd: &mut Command) {}

/// `exit N` or `signal N`.
pub fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit {code}"),
        (None, Some(signal)) => format!("signal {signal}"),
        (None, None) => "unknown".to_owned(),
    }
}

/// `line` without ANSI escape sequences (`ESC [ ... letter`).
pub fn strip_ansi(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            if chars.peek() == Some(&'[') {
                chars.next();
                for d in chars.by_ref() {
                    if d.is_ascii_alphabetic() {
                        break;
                    }
                }
            }
            continue;
        }
        out.push(c);
    }
    out
}

impl Supervisor {
    /// No children yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Starts `spec` in a new process group, set to get SIGTERM when lab dies (Linux); returns
    /// its index.
    pub fn spawn(&mut self, spec: ChildSpec) -> Result<usize> {
        let log = std::fs::File::create(&spec.log)
            .with_context(|| format!("creating {}", spec.log.display()))?;
        let mut cmd = Command::new(&spec.program);
        cmd.args(&spec.args)
            .envs(spec.env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .process_group(0);
        die_with_parent(&mut cmd);
        if self.spawner.is_none() {
            self.spawner = Some(Spawner::start()?);
        }
        let spawner = self.spawner.as_ref().context("no spawner thread")?;
        let mut child = spawner
            .spawn(cmd)
            .with_context(|| format!("starting {} ({})", spec.name, spec.program.display()))?;
        let pid = child.id();
        tracing::debug!(name = %spec.name, pid, "child started");
        let tail = Arc::new(Mutex::new(VecDeque::with_capacity(TAIL_LINES)));
        let reader = child.stderr.take().map(|stderr| {
            let tail = tail.clone();
            let mut log = std::io::BufWriter::new(log);
            std::thread::spawn(move || {
                for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                    let line = strip_ansi(&line);
                    let _ = writeln!(log, "{line}");
                    let mut t = tail.lock().unwrap_or_else(PoisonError::into_inner);
                    if t.len() == TAIL_LINES {
                        t.pop_front();
                    }
                    t.push_back(line);
                }
                let _ = log.flush();
            })
        });
        self.children.push(Supervised {
            name: spec.name,
            pid,
            child,
            tail,
            reader,
            status: None,
            terminated: false,
            killed: false,
        });
        Ok(self.children.len() - 1)
    }

    /// `(name, pid)` of every child started.
    pub fn pids(&self) -> Vec<(String, u32)> {
        self.children
            .iter()
            .map(|c| (c.name.clone(), c.pid))
            .collect()
    }

    /// Name of child `index`.
    pub fn name(&self, index: usize) -> &str {
        self.children.get(index).map_or("?", |c| c.name.as_str())
    }

    /// The last `n` lines of child `index`'s stderr.
    pub fn tail(&self, index: usize, n: usize) -> Vec<String> {
        let Some(c) = self.children.get(index) else {
            return Vec::new();
        };
        let t = c.tail.lock().unwrap_or_else(PoisonError::into_inner);
        t.iter().skip(t.len().saturating_sub(n)).cloned().collect()
    }

    /// Whether a line of child `index`'s kept stderr contains `needle`.
    pub fn has_line(&self, index: usize, needle: &str) -> bool {
        self.line_with(index, needle).is_some()
    }

    /// The first line of child `index`'s kept stderr that contains `needle`.
    pub fn line_with(&self, index: usize, needle: &str) -> Option<String> {
        let c = self.children.get(index)?;
        let tail = c.tail.lock().unwrap_or_else(PoisonError::into_inner);
        tail.iter().find(|l| l.contains(needle)).cloned()
    }

    /// The first child found to have exited since the last call: `(index, status)`.
    pub fn poll_exit(&mut self) -> Result<Option<(usize, ExitStatus)>> {
        for (i, c) in self.children.iter_mut().enumerate() {
            if c.status.is_some() {
                continue;
            }
            if let Some(status) = c
                .child
                .try_wait()
                .with_context(|| format!("waiting for {}", c.name))?
            {
                c.status = Some(status);
                return Ok(Some((i, status)));
            }
        }
        Ok(None)
    }

    /// Waits until child `index` logs a line containing `needle`. Fails when it exits first,
    /// when another child exits, on `interrupted`, or after `timeout`.
    pub fn wait_for_line(
        &mut self,
        index: usize,
        needle: &str,
        timeout: Duration,
        interrupted: &AtomicBool,
    ) -> Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            if self.has_line(index, needle) {
                return Ok(());
            }
            if interrupted.load(Ordering::Relaxed) {
                bail!("interrupted");
            }
            if let Some((i, status)) = self.poll_exit()? {
                bail!("{}", self.exit_message(i, status, "while starting"));
            }
            if Instant::now() > deadline {
                bail!(
                    "{} did not report {needle:?} within {:.0} s; its last lines:\n{}",
                    self.name(index),
                    timeout.as_secs_f64(),
                    self.tail(index, 15).join("\n")
                );
            }
            std::thread::sleep(POLL);
        }
    }

    /// "`name` exited with `status` `when`; its last lines: ..."
    pub fn exit_message(&self, index: usize, status: ExitStatus, when: &str) -> String {
        format!(
            "{} (pid {}) exited with {} {when}; its last lines:\n{}",
            self.name(index),
            self.children.get(index).map_or(0, |c| c.pid),
            describe(status),
            self.tail(index, 15).join("\n")
        )
    }

    /// Sends SIGTERM to the process groups of the children `indices` still running, waits up
    /// to `grace` for them, then SIGKILLs the rest and reaps them.
    pub fn stop(&mut self, indices: &[usize], grace: Duration) {
        for &i in indices {
            if let Some(c) = self.children.get_mut(i) {
                reap(c);
                if c.status.is_none() {
                    signal_group(c, Signal::SIGTERM);
                    c.terminated = true;
                }
            }
        }
        let deadline = Instant::now() + grace;
        loop {
            let mut running = false;
            for &i in indices {
                if let Some(c) = self.children.get_mut(i) {
                    reap(c);
                    running |= c.status.is_none();
                }
            }
            if !running || Instant::now() > deadline {
                break;
            }
            std::thread::sleep(POLL);
        }
        for &i in indices {
            if let Some(c) = self.children.get_mut(i) {
                reap(c);
                if c.status.is_none() {
                    tracing::warn!(name = %c.name, pid = c.pid, "no exit after SIGTERM: SIGKILL");
                    signal_group(c, Signal::SIGKILL);
                    c.killed = true;
                    c.status = c.child.wait().ok();
                }
                if let Some(reader) = c.reader.take() {
                    let _ = reader.join();
                }
            }
        }
    }

    /// Stops every child (see [`Self::stop`]) in `order` (groups of indices stopped one after
    /// another), then any left over, and reports how each ended.
    pub fn stop_all(&mut self, order: &[Vec<usize>], grace: Duration) -> Vec<ChildExit> {
        for group in order {
            self.stop(group, grace);
        }
        let all: Vec<usize> = (0..self.children.len()).collect();
        self.stop(&all, grace);
        self.children
            .iter()
            .map(|c| ChildExit {
                name: c.name.clone(),
                pid: c.pid,
                exit: c.status.map_or_else(|| "unknown".to_owned(), describe),
                clean: !c.killed
                    && c.status.is_some_and(|s| {
                        s.success() || (c.terminated && s.signal() == Some(Signal::SIGTERM as i32))
                    }),
                killed: c.killed,
            })
            .collect()
    }
}

fn reap(c: &mut Supervised) {
    if c.status.is_none()
        && let Ok(Some(status)) = c.child.try_wait()
    {
        c.status = Some(status);
    }
}

/// Signals the child's process group (its pid; it is not reaped yet, so the id is still its).
fn signal_group(c: &Supervised, signal: Signal) {
    let Ok(pgid) = i32::try_from(c.pid) else {
        return;
    };
    if let Err(err) = killpg(Pid::from_raw(pgid), signal) {
        tracing::debug!(name = %c.name, pid = c.pid, %err, ?signal, "signal not delivered");
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        let all: Vec<usize> = (0..self.children.len()).collect();
        self.stop(&all, Duration::from_secs(5));
    }
}

/// A flag set when lab gets SIGINT (Ctrl-C) or SIGTERM, from a small thread with its own
/// signal-only runtime. From then on those signals no longer end lab at once: the caller polls
/// the flag and stops its children first.
pub fn watch_interrupts() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    let set = flag.clone();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .build()
        .context("starting the signal runtime")?;
    // register both before returning, so a signal right after this call is caught
    let (mut int, mut term) = runtime
        .block_on(async {
            use tokio::signal::unix::{SignalKind, signal};
            Ok::<_, std::io::Error>((
                signal(SignalKind::interrupt())?,
                signal(SignalKind::terminate())?,
            ))
        })
        .context("installing the SIGINT/SIGTERM handlers")?;
    std::thread::Builder::new()
        .name("lab-signals".into())
        .spawn(move || {
            runtime.block_on(async {
                loop {
                    tokio::select! {
                        _ = int.recv() => {}
                        _ = term.recv() => {}
                    }
                    tracing::info!("interrupted: stopping the children");
                    set.store(true, Ordering::Relaxed);
                }
            });
        })
        .context("starting the signal thread")?;
    Ok(flag)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ansi_sequences_are_removed() {
        assert_eq!(
            strip_ansi("\u{1b}[2m2026\u{1b}[0m \u{1b}[32m INFO\u{1b}[0m a \u{1b}[3mpid\u{1b}[0m=3"),
            "2026  INFO a pid=3"
        );
        assert_eq!(strip_ansi("plain"), "plain");
    }

    #[test]
    fn a_child_is_stopped_with_sigterm_and_reported() {
        let dir = std::env::temp_dir().join(format!("lab-supervisor-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut s = Supervisor::new();
        let i = s
            .spawn(ChildSpec {
                name: "sleeper".into(),
                program: "sh".into(),
                args: vec!["-c".into(), "echo ready >&2; exec sleep 30".into()],
                env: Vec::new(),
                log: dir.join("sleeper.log"),
            })
            .unwrap();
        let never = AtomicBool::new(false);
        s.wait_for_line(i, "ready", Duration::from_secs(10), &never)
            .unwrap();
        let exits = s.stop_all(&[vec![i]], Duration::from_secs(5));
        assert_eq!(exits[0].exit, "signal 15");
        assert!(exits[0].clean && !exits[0].killed, "{exits:?}");
        let log = std::fs::read_to_string(dir.join("sleeper.log")).unwrap();
        assert_eq!(log.trim(), "ready");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn children_outlive_the_thread_that_asked_for_them() {
        // PR_SET_PDEATHSIG fires when the forking thread exits: the spawner thread forks, so a
        // caller's short-lived thread does not take the child with it
        let dir = std::env::temp_dir().join(format!("lab-supervisor-t-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("sleeper.log");
        let mut s = std::thread::spawn(move || {
            let mut s = Supervisor::new();
            s.spawn(ChildSpec {
                name: "sleeper".into(),
                program: "sh".into(),
                args: vec!["-c".into(), "echo ready >&2; exec sleep 30".into()],
                env: Vec::new(),
                log,
            })
            .unwrap();
            s
        })
        .join()
        .unwrap();
        let never = AtomicBool::new(false);
        s.wait_for_line(0, "ready", Duration::from_secs(10), &never)
            .unwrap();
        std::thread::sleep(Duration::from_millis(300));
        assert_eq!(s.poll_exit().unwrap(), None, "the child still runs");
        let exits = s.stop_all(&[vec![0]], Duration::from_secs(5));
        assert!(exits[0].clean && exits[0].exit == "signal 15", "{exits:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_early_exit_is_reported_with_its_last_lines() {
        let dir = std::env::temp_dir().join(format!("lab-supervisor-x-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut s = Supervisor::new();
        let i = s
            .spawn(ChildSpec {
                name: "failing".into(),
                program: "sh".into(),
                args: vec!["-c".into(), "echo broken checkpoint >&2; exit 3".into()],
                env: Vec::new(),
                log: dir.join("failing.log"),
            })
            .unwrap();
        let never = AtomicBool::new(false);
        let err = s
            .wait_for_line(i, "never printed", Duration::from_secs(10), &never)
            .unwrap_err()
            .to_string();
        assert!(err.contains("failing") && err.contains("exit 3"), "{err}");
        std::thread::sleep(Duration::from_millis(100));
        drop(s);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
