//! `DIR/summary.md`: one table of every evaluation of the invocation (method x N x p, and the
//! shadow-zone scenario) with explored cells at the horizon, collisions per episode, victims
//! found and the uplink delivery ratio (mean +- standard deviation over seeds), and a plain
//! statement, computed from those numbers, of whether the paper's ordering (HMAAC above MAAC
//! above REINFORCE in explored cells at large N and high p) holds here.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use super::figures::write;
use super::protocol::{Lab, Method, Plan, TEST_LOSSES, TRAIN_LOSS, mean_std, permille};
use crate::eval::EvalReport;

/// Mean +- std of a per-seed number, formatted.
fn cell(values: &[f64], digits: usize) -> String {
    let (m, s) = mean_std(values);
    format!("{m:.digits$} +- {s:.digits$}")
}

type Group = (bool, u32, usize, Method);

fn groups(lab: &Lab<'_>) -> BTreeMap<Group, Vec<EvalReport>> {
    let mut groups: BTreeMap<Group, Vec<EvalReport>> = BTreeMap::new();
    for (k, r) in lab.results() {
        groups
            .entry((k.shadow, k.loss_permille, k.agents, k.method))
            .or_default()
            .push(r.clone());
    }
    groups
}

fn explored_mean(groups: &BTreeMap<Group, Vec<EvalReport>>, g: Group) -> Option<f64> {
    groups
        .get(&g)
        .map(|rs| mean_std(&rs.iter().map(|r| r.explored().0).collect::<Vec<_>>()).0)
}

/// The ordering verdict of one (scenario, p, N): `None` when a learner was not evaluated there.
fn verdict(
    groups: &BTreeMap<Group, Vec<EvalReport>>,
    shadow: bool,
    p: u32,
    n: usize,
) -> Option<(bool, [f64; 3])> {
    let e = |m| explored_mean(groups, (shadow, p, n, m));
    let (h, m, r) = (e(Method::Hmaac)?, e(Method::Maac)?, e(Method::Reinforce)?);
    Some((h > m && m > r, [h, m, r]))
}

/// Writes `DIR/summary.md`.
pub fn write_summary(lab: &Lab<'_>, plan: &Plan, out: &Path, elapsed_s: f64) -> Result<()> {
    let groups = groups(lab);
    let mut md = String::from("# HMAAC experiments: summary\n\n");
    writeln!(
        md,
        "Protocol: every learner trained once per (N, seed) at p = {TRAIN_LOSS} (Bernoulli, both \
         directions) on training layouts, {} episodes of {} steps; the shadow-zone set trained \
         on the shadow_zones scenario with shadow zones on the link and p = 0. Frozen, then \
         evaluated on {} unseen test layouts per seed; seeds {:?}. Values are mean +- standard \
         deviation over seeds of each seed's mean over test episodes. `collisions (UAV-UAV)` \
         are inter-agent pairs per episode, `all collisions` adds obstacle hits. Delivery is \
         the uplink delivered/sent ratio (`-`: the method sends nothing). Trainings run by this \
         invocation: {}, reused from DIR/runs: {}. Wall time {elapsed_s:.0} s.\n",
        plan.train_episodes,
        plan.horizon,
        plan.test_episodes,
        plan.seeds,
        lab.trainings_run,
        lab.trainings_cached,
    )?;
    md.push_str(
        "| scenario | p | N | method | explored cells | collisions (UAV-UAV) | all collisions | \
         victims found | delivery ratio | seeds |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for ((shadow, p, n, method), reports) in &groups {
        let per = |f: &dyn Fn(&EvalReport) -> f64| reports.iter().map(f).collect::<Vec<f64>>();
        let delivery: Vec<f64> = reports.iter().filter_map(|r| r.delivered_ratio).collect();
        let delivery = if delivery.is_empty() {
            "-".to_owned()
        } else {
            cell(&delivery, 3)
        };
        writeln!(
            md,
            "| {} | {} | {n} | {} | {} | {} | {} | {} | {delivery} | {} |",
            if *shadow { "shadow zones" } else { "bernoulli" },
            f64::from(*p) / 1000.0,
            method.name(),
            cell(&per(&|r| r.explored().0), 1),
            cell(&per(&|r| r.collisions_uav().0), 1),
            cell(&per(&|r| r.collisions().0), 1),
            cell(&per(&|r| r.victims().0), 2),
            reports.len()
        )?;
    }

    md.push_str("\n## The paper's ordering (explored cells: HMAAC > MAAC > REINFORCE)\n\n");
    let Some(&largest) = plan.agents.iter().max() else {
        write(&out.join("summary.md"), &md)?;
        return Ok(());
    };
    let mut checked = Vec::new();
    for p in TEST_LOSSES {
        if let Some(v) = verdict(&groups, false, permille(p), largest) {
            checked.push((format!("N = {largest}, p = {p}"), v));
        }
    }
    if let Some(v) = verdict(&groups, true, 0, largest) {
        checked.push((format!("N = {largest}, shadow zones"), v));
    }
    if checked.is_empty() {
        md.push_str("Not checked: the learners were not evaluated at the largest N in this run.\n");
    }
    for (what, (holds, [h, m, r])) in &checked {
        writeln!(
            md,
            "- {what}: HMAAC {h:.1}, MAAC {m:.1}, REINFORCE {r:.1} -> the ordering {}.",
            if *holds { "holds" } else { "does NOT hold" }
        )?;
    }
    let high = TEST_LOSSES.iter().copied().fold(0.0f64, f64::max);
    if let Some((_, (holds, _))) = checked
        .iter()
        .find(|(w, _)| w == &format!("N = {largest}, p = {high}"))
    {
        writeln!(
            md,
            "\n**Verdict at the largest N ({largest}) and highest p ({high}): the paper's ordering \
             {} in these runs.**",
            if *holds { "holds" } else { "does not hold" }
        )?;
    }
    write(&out.join("summary.md"), &md)
}
