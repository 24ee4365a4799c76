//! Figs. 4-8 of the paper: each writes `DIR/figN.csv` (long format, one row per point, with
//! the mean and the standard deviation over seeds) and `DIR/figN.png` (the paper's panels, axes
//! and legend; bands are mean +- one standard deviation over seeds).

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use anyhow::{Context, Result, bail};

use super::panels::{self, Panel};
use super::protocol::{FIGURE_METHODS, LEARNERS, Lab, TEST_LOSSES, mean_std};
use crate::eval::EvalReport;
use crate::plot::Series;

/// Columns of `fig4.csv`.
pub const FIG4_HEADER: &str = "agents,method,episode,reward_mean,reward_std,seeds";
/// Columns of `fig5.csv`.
pub const FIG5_HEADER: &str = "loss,method,step,explored_mean,explored_std,seeds";
/// Columns of `fig6.csv`.
pub const FIG6_HEADER: &str = "loss,method,agents,explored_mean,explored_std,seeds";
/// Columns of `fig7.csv`.
pub const FIG7_HEADER: &str = "loss,method,agents,collisions_uav_mean,collisions_uav_std,seeds";
/// Columns of `fig8.csv`.
pub const FIG8_HEADER: &str = "method,agents,explored_mean,explored_std,collisions_uav_mean,\
collisions_uav_std,seeds";

/// Writes `text` to `path`.
pub fn write(path: &Path, text: &str) -> Result<()> {
    fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// A series with its band from `(x, mean, std)` points.
pub fn series(name: &str, points: &[(f64, f64, f64)]) -> Series {
    Series {
        name: name.to_owned(),
        points: points.iter().map(|&(x, m, _)| (x, m)).collect(),
        band: Some(points.iter().map(|&(x, m, s)| (x, m - s, m + s)).collect()),
    }
}

/// Mean and spread over seeds of one number per report.
pub fn over(reports: &[EvalReport], f: impl Fn(&EvalReport) -> f64) -> (f64, f64) {
    mean_std(&reports.iter().map(f).collect::<Vec<_>>())
}

fn panel_letter(k: usize) -> char {
    (b'a' + (k % 26) as u8) as char
}

/// The mean reward per agent of every training episode of a run (`metrics.csv` column 2).
fn training_rewards(dir: &Path, episodes: u32) -> Result<Vec<f64>> {
    let path = dir.join("metrics.csv");
    let text = fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let rewards = text
        .lines()
        .skip(1)
        .take(episodes as usize)
        .map(|l| {
            l.split(',')
                .nth(1)
                .and_then(|v| v.parse::<f64>().ok())
                .with_context(|| format!("{}: bad row {l:?}", path.display()))
        })
        .collect::<Result<Vec<f64>>>()?;
    if rewards.is_empty() {
        bail!("{}: no training episodes", path.display());
    }
    Ok(rewards)
}

/// Fig. 4: total reward per agent vs training episode, one panel per N, at p = 0.4.
pub fn fig4(lab: &mut Lab<'_>, out: &Path) -> Result<()> {
    let plan = lab.plan().clone();
    let mut csv = format!("{FIG4_HEADER}\n");
    let mut figure = Vec::new();
    for (k, &n) in plan.fig4_agents.iter().enumerate() {
        let mut lines = Vec::new();
        for method in LEARNERS {
            let mut runs = Vec::new();
            for &seed in &plan.seeds {
                let dir = lab.ensure_trained(method, n, false, seed)?;
                runs.push(training_rewards(&dir, plan.train_episodes)?);
            }
            let len = runs.iter().map(Vec::len).min().unwrap_or(0);
            let points: Vec<(f64, f64, f64)> = (0..len)
                .map(|e| {
                    let (m, s) = mean_std(&runs.iter().map(|r| r[e]).collect::<Vec<_>>());
                    (e as f64, m, s)
                })
                .collect();
            for &(e, m, s) in &points {
                writeln!(
                    csv,
                    "{n},{},{e},{m:.4},{s:.4},{}",
                    method.name(),
                    runs.len()
                )?;
            }
            lines.push(series(method.label(), &points));
        }
        figure.push(Panel {
            title: format!("({}) N = {n}", panel_letter(k)),
            x_label: "training episode".into(),
            y_label: "total reward per agent".into(),
            series: lines,
            colors: LEARNERS.iter().map(|m| m.color()).collect(),
            y_from_zero: false,
        });
    }
    write(&out.join("fig4.csv"), &csv)?;
    let png = out.join("fig4.png");
    panels::draw(
        &png,
        &format!(
            "Fig. 4: total reward per agent vs training episodes (p = {})",
            super::protocol::TRAIN_LOSS
        ),
        &figure,
    )
    .with_context(|| format!("drawing {}", png.display()))
}

/// Fig. 5: explored cells vs step for N = `fig5_agents`, one panel per test p.
pub fn fig5(lab: &mut Lab<'_>, out: &Path) -> Result<()> {
    let n = lab.plan().fig5_agents;
    let mut csv = format!("{FIG5_HEADER}\n");
    let mut figure = Vec::new();
    for (k, p) in TEST_LOSSES.into_iter().enumerate() {
        let mut lines = Vec::new();
        for method in FIGURE_METHODS {
            let reports = lab.over_seeds(method, n, p, false)?;
            let curves: Vec<Vec<f64>> = reports.iter().map(EvalReport::explored_per_step).collect();
            let len = curves.iter().map(Vec::len).min().unwrap_or(0);
            let points: Vec<(f64, f64, f64)> = (0..len)
                .map(|t| {
                    let (m, s) = mean_std(&curves.iter().map(|c| c[t]).collect::<Vec<_>>());
                    ((t + 1) as f64, m, s)
                })
                .collect();
            for &(t, m, s) in &points {
                writeln!(
                    csv,
                    "{p},{},{t},{m:.4},{s:.4},{}",
                    method.name(),
                    reports.len()
                )?;
            }
            lines.push(series(method.label(), &points));
        }
        figure.push(Panel {
            title: format!("({}) p = {p}", panel_letter(k)),
            x_label: "steps".into(),
            y_label: "explored cells".into(),
            series: lines,
            colors: FIGURE_METHODS.iter().map(|m| m.color()).collect(),
            y_from_zero: true,
        });
    }
    write(&out.join("fig5.csv"), &csv)?;
    let png = out.join("fig5.png");
    panels::draw(
        &png,
        &format!("Fig. 5: explored cells vs steps, {n} agents (test layouts)"),
        &figure,
    )
    .with_context(|| format!("drawing {}", png.display()))
}

/// One metric vs the number of agents, one panel per test p (Figs. 6 and 7).
fn vs_agents(
    lab: &mut Lab<'_>,
    metric: impl Fn(&EvalReport) -> f64 + Copy,
    y_label: &str,
) -> Result<(String, Vec<Panel>)> {
    let agents = lab.plan().agents.clone();
    let mut csv = String::new();
    let mut figure = Vec::new();
    for (k, p) in TEST_LOSSES.into_iter().enumerate() {
        let mut lines = Vec::new();
        for method in FIGURE_METHODS {
            let mut points = Vec::new();
            let mut seeds = 0;
            for &n in &agents {
                let reports = lab.over_seeds(method, n, p, false)?;
                seeds = reports.len();
                let (m, s) = over(&reports, metric);
                points.push((n as f64, m, s));
            }
            for &(n, m, s) in &points {
                writeln!(csv, "{p},{},{n},{m:.4},{s:.4},{seeds}", method.name())?;
            }
            lines.push(series(method.label(), &points));
        }
        figure.push(Panel {
            title: format!("({}) p = {p}", panel_letter(k)),
            x_label: "number of agents".into(),
            y_label: y_label.into(),
            series: lines,
            colors: FIGURE_METHODS.iter().map(|m| m.color()).collect(),
            y_from_zero: true,
        });
    }
    Ok((csv, figure))
}

/// Fig. 6: explored cells at the horizon vs number of agents.
pub fn fig6(lab: &mut Lab<'_>, out: &Path) -> Result<()> {
    let (rows, figure) = vs_agents(lab, |r| r.explored().0, "explored cells")?;
    write(&out.join("fig6.csv"), &format!("{FIG6_HEADER}\n{rows}"))?;
    let png = out.join("fig6.png");
    panels::draw(
        &png,
        "Fig. 6: explored cells vs number of agents (test layouts)",
        &figure,
    )
    .with_context(|| format!("drawing {}", png.display()))
}

/// Fig. 7: inter-agent collisions per episode vs number of agents.
pub fn fig7(lab: &mut Lab<'_>, out: &Path) -> Result<()> {
    let (rows, figure) = vs_agents(
        lab,
        |r| r.collisions_uav().0,
        "inter-agent collisions per episode",
    )?;
    write(&out.join("fig7.csv"), &format!("{FIG7_HEADER}\n{rows}"))?;
    let png = out.join("fig7.png");
    panels::draw(
        &png,
        "Fig. 7: inter-agent (UAV-UAV) collisions per episode vs number of agents",
        &figure,
    )
    .with_context(|| format!("drawing {}", png.display()))
}

/// Fig. 8: the shadow-zone scenario, explored cells and collisions vs number of agents.
pub fn fig8(lab: &mut Lab<'_>, out: &Path) -> Result<()> {
    let agents = lab.plan().agents.clone();
    let mut csv = format!("{FIG8_HEADER}\n");
    let (mut explored, mut collisions) = (Vec::new(), Vec::new());
    for method in FIGURE_METHODS {
        let (mut e, mut c) = (Vec::new(), Vec::new());
        for &n in &agents {
            let reports = lab.over_seeds(method, n, 0.0, true)?;
            let (em, es) = over(&reports, |r| r.explored().0);
            let (cm, cs) = over(&reports, |r| r.collisions_uav().0);
            writeln!(
                csv,
                "{},{n},{em:.4},{es:.4},{cm:.4},{cs:.4},{}",
                method.name(),
                reports.len()
            )?;
            e.push((n as f64, em, es));
            c.push((n as f64, cm, cs));
        }
        explored.push(series(method.label(), &e));
        collisions.push(series(method.label(), &c));
    }
    write(&out.join("fig8.csv"), &csv)?;
    let png = out.join("fig8.png");
    let figure = [
        Panel {
            title: "(b) explored cells".into(),
            x_label: "number of agents".into(),
            y_label: "explored cells".into(),
            series: explored,
            colors: FIGURE_METHODS.iter().map(|m| m.color()).collect(),
            y_from_zero: true,
        },
        Panel {
            title: "(c) inter-agent collisions".into(),
            x_label: "number of agents".into(),
            y_label: "collisions per episode".into(),
            series: collisions,
            colors: FIGURE_METHODS.iter().map(|m| m.color()).collect(),
            y_from_zero: true,
        },
    ];
    panels::draw(
        &png,
        "Fig. 8: shadow zones (four buildings block the CP link)",
        &figure,
    )
    .with_context(|| format!("drawing {}", png.display()))
}
