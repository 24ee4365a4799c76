//! Running a Python baseline script as a child process and reading the one JSON object it
//! prints. Never fails: a missing interpreter, a missing numpy or a broken script becomes the
//! reason in [`PythonOutcome::result`], so a bench still reports its Rust figures.

use std::io::Write as _;
use std::path::Path;
use std::process::{Command, Stdio};

use serde_json::{Map, Value};

/// What a baseline script printed, or why there is nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct PythonOutcome {
    /// The interpreter asked for.
    pub python: String,
    /// The script's JSON object (with every required figure positive and finite), or the
    /// reason it is missing.
    pub result: Result<Map<String, Value>, String>,
}

impl PythonOutcome {
    /// The figure `key` of a successful run.
    pub fn figure(&self, key: &str) -> Option<f64> {
        self.result
            .as_ref()
            .ok()
            .and_then(|m| m.get(key))
            .and_then(Value::as_f64)
    }
}

/// Runs `python script args...`, feeding `stdin` if given, and parses its stdout as one JSON
/// object in which every key of `required` is a positive finite number.
pub fn run_json(
    python: &Path,
    script: &Path,
    args: &[String],
    stdin: Option<&[u8]>,
    required: &[&str],
) -> PythonOutcome {
    PythonOutcome {
        python: python.display().to_string(),
        result: run(python, script, args, stdin, required),
    }
}

fn run(
    python: &Path,
    script: &Path,
    args: &[String],
    stdin: Option<&[u8]>,
    required: &[&str],
) -> Result<Map<String, Value>, String> {
    let mut child = Command::new(python)
        .arg(script)
        .args(args)
        .stdin(if stdin.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot run {}: {e}", python.display()))?;
    if let (Some(bytes), Some(mut pipe)) = (stdin, child.stdin.take()) {
        pipe.write_all(bytes)
            .map_err(|e| format!("writing to {}: {e}", script.display()))?;
    }
    let output = child
        .wait_with_output()
        .map_err(|e| format!("waiting for {}: {e}", python.display()))?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        let last = stderr
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("no message");
        return Err(format!(
            "{} {} exited with {}: {}",
            python.display(),
            script.display(),
            output.status,
            last.trim()
        ));
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let object: Map<String, Value> = serde_json::from_str(stdout.trim())
        .map_err(|e| format!("{} printed no JSON object: {e}", script.display()))?;
    for key in required {
        let ok = object
            .get(*key)
            .and_then(Value::as_f64)
            .is_some_and(|x| x.is_finite() && x > 0.0);
        if !ok {
            return Err(format!("{} printed no positive {key}", script.display()));
        }
    }
    Ok(object)
}
