//! [`TeamContext`]: the team's explored map as the CP can know it, from the observations that
//! reach it, and the per-UAV directions to its unexplored cells that the CP sends in `a_c`.
//!
//! # What the CP knows
//!
//! Every observation `o_i` that reaches the CP carries the UAV's position (scalars 0, 1, 6, 7:
//! the cell its grid is centred on) and a window of its own explored map and of the obstacles
//! it senses (world frame, channels `"full"` or `"full_coarse"`). [`TeamContext::observe`]
//! decodes that window into the area and keeps the union: a cell is *team-explored* once any
//! UAV's window that got through showed it explored, *blocked* once any showed an obstacle.
//! Nothing else goes up the link for it; a lost observation only leaves the map staler. Each
//! UAV's *last known cell* is the centre of its latest window.
//!
//! # What it sends: [`CONTEXT_DIMS`] values per UAV, in `-1..=1`
//!
//! For each of the four compass cones around the UAV's last known cell, in the order of the
//! discrete moves, north, east, south, west (the cone of north holds the cells `dn` rows north
//! and `de` columns east with `dn >= 1` and `|de| <= dn`; diagonals belong to both cones), over
//! the *targets*, the cells inside the area neither team-explored nor blocked:
//!
//! | index | value |
//! |---|---|
//! | 0..4 | nearness of the nearest target in the cone: `1 - 2 (d - 1) / (rows + cols)` for its Manhattan distance `d`, clamped to `-1..=1`; `-1` with no target in the cone |
//! | 4..8 | the share of all targets in the cone, `2 s - 1` (`-1` when there are none) |
//!
//! A UAV the CP has not heard from this episode gets zeros. These values are the tail of the
//! UAV's `a_c` (`[net] coord_context = "team_map"`): the CP's learned `mu_h` fills the rest.
//!
//! # What it shares: the map itself
//!
//! With `[net] share_team_map` the CP broadcasts the map after every decision step as
//! `HMAAC_TEAM_MAP` blocks of rows ([`TeamContext::blocks`], [`map_blocks`]); a UAV merges
//! every block of its episode ([`merge_block`]) and its own map into its *known* map, which is
//! the explored channel of its observation. The lab's in-process radio carries the same blocks
//! as the deployed groundstation and onboard.

use crate::config::{Frame, GridChannels, TaskConfig};
use crate::explored::ExploredMap;
use crate::grid::{Cell, GridSpec};
use msg::team_map::TeamMapBlock;

use crate::observation::{
    CHANNEL_EXPLORED, CHANNEL_OBSTACLES, ObservationLayout, SCALAR_CELL_EAST, SCALAR_CELL_NORTH,
    SCALAR_EAST, SCALAR_NORTH,
};

/// Values per UAV that [`TeamContext::write`] fills.
pub const CONTEXT_DIMS: usize = 8;

/// Why a task config cannot give a team context.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TeamContextError {
    /// The observation has no explored channel to build the map from.
    #[error(
        "the team map needs the own explored map in the observation (channels = \"full\" or \"full_coarse\")"
    )]
    NoExploredChannel,
    /// The body-frame grid is rotated by a heading the CP would have to undo.
    #[error("the team map needs the world-frame observation grid (observation.frame = \"world\")")]
    BodyFrame,
}

/// The CP's team map and the UAVs' last known cells (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct TeamContext {
    layout: ObservationLayout,
    spec: GridSpec,
    explored: ExploredMap,
    blocked: ExploredMap,
    cells: Vec<Option<Cell>>,
    episode: Option<u64>,
}

impl TeamContext {
    /// An empty map for `agents` UAVs observing with `task`'s layout.
    pub fn new(task: &TaskConfig, agents: usize) -> Result<Self, TeamContextError> {
        let layout = task.observation_layout();
        if layout.channels() == GridChannels::ObstaclesOnly {
            return Err(TeamContextError::NoExploredChannel);
        }
        if layout.frame() == Frame::Body {
            return Err(TeamContextError::BodyFrame);
        }
        Ok(Self {
            layout,
            spec: task.area,
            explored: ExploredMap::new(&task.area),
            blocked: ExploredMap::new(&task.area),
            cells: vec![None; agents],
            episode: None,
        })
    }

    /// Forgets the map and the cells (a new episode).
    pub fn reset(&mut self) {
        self.explored.clear();
        self.blocked.clear();
        self.cells.fill(None);
        self.episode = None;
    }

    /// [`Self::reset`] when `episode` differs from the one of the last call (for a CP that
    /// learns of episodes from the steps it coordinates).
    pub fn begin_episode(&mut self, episode: u64) {
        if self.episode != Some(episode) {
            self.reset();
            self.episode = Some(episode);
        }
    }

    /// Cells the CP knows to be explored.
    pub fn explored(&self) -> &ExploredMap {
        &self.explored
    }

    /// UAV `agent`'s last known cell (`None` before its first observation, or out of range).
    pub fn cell(&self, agent: usize) -> Option<Cell> {
        self.cells.get(agent).copied().flatten()
    }

    /// The grid's centre cell of an observation vector (world frame).
    fn center(&self, obs: &[f32]) -> Option<Cell> {
        let value = |i: usize| obs.get(i).copied().filter(|v| v.is_finite());
        let cell_m = self.spec.cell_m();
        let centre_row = |norm: f32, offset: f32, extent: f64| {
            let pos = (f64::from(norm) + 1.0) / 2.0 * extent;
            let edge = pos - (f64::from(offset) + 1.0) / 2.0 * cell_m;
            let row = (edge / cell_m).round();
            // a position clamped far outside the area: its nearest in-range index
            row.clamp(-1e6, 1e6) as i32
        };
        Some(Cell::new(
            centre_row(
                value(SCALAR_NORTH)?,
                value(SCALAR_CELL_NORTH)?,
                self.spec.north_extent_m(),
            ),
            centre_row(
                value(SCALAR_EAST)?,
                value(SCALAR_CELL_EAST)?,
                self.spec.east_extent_m(),
            ),
        ))
    }

    /// Merges UAV `agent`'s observation `obs` (the layout's flat vector) into the map and makes
    /// its centre the UAV's last known cell. An observation of the wrong length, with
    /// non-finite position terms, or for an agent out of range changes nothing (`false`).
    pub fn observe(&mut self, agent: usize, obs: &[f32]) -> bool {
        if obs.len() != self.layout.len() || agent >= self.cells.len() {
            return false;
        }
        let Some(center) = self.center(obs) else {
            return false;
        };
        let side = usize::from(self.layout.side());
        let half = (side / 2) as i32;
        for r in 0..side {
            for k in 0..side {
                let cell = center.offset(half - r as i32, k as i32 - half);
                if !self.spec.contains_cell(cell) {
                    continue;
                }
                let at = |channel| {
                    self.layout
                        .grid_index(channel, r, k)
                        .is_some_and(|i| obs[i] > 0.5)
                };
                if at(CHANNEL_EXPLORED) {
                    self.explored.mark(cell);
                }
                if at(CHANNEL_OBSTACLES) {
                    self.blocked.mark(cell);
                }
            }
        }
        self.cells[agent] = Some(center);
        true
    }

    /// Writes UAV `agent`'s [`CONTEXT_DIMS`] values into `out` (zeros when it has not been
    /// heard from). Does nothing when `out` is shorter.
    pub fn write(&self, agent: usize, out: &mut [f32]) {
        let Some(out) = out.get_mut(..CONTEXT_DIMS) else {
            return;
        };
        let Some(at) = self.cell(agent) else {
            out.fill(0.0);
            return;
        };
        // per cone: nearest Manhattan distance, target count
        let mut nearest = [u32::MAX; 4];
        let mut count = [0u32; 4];
        let mut total = 0u32;
        for cell in self.spec.cells() {
            if self.explored.is_explored(cell) || self.blocked.is_explored(cell) {
                continue;
            }
            total += 1;
            let (dn, de) = (cell.row - at.row, cell.col - at.col);
            let (an, ae) = (dn.abs(), de.abs());
            let d = an.unsigned_abs() + ae.unsigned_abs();
            let cones = [
                dn > 0 && ae <= dn,
                de > 0 && an <= de,
                dn < 0 && ae <= an,
                de < 0 && an <= ae,
            ];
            for (c, inside) in cones.into_iter().enumerate() {
                if inside {
                    nearest[c] = nearest[c].min(d);
                    count[c] += 1;
                }
            }
        }
        let span = f32::from(self.spec.rows()) + f32::from(self.spec.cols());
        for c in 0..4 {
            out[c] = if nearest[c] == u32::MAX {
                -1.0
            } else {
                (1.0 - 2.0 * (nearest[c] as f32 - 1.0) / span).clamp(-1.0, 1.0)
            };
            out[4 + c] = if total == 0 {
                -1.0
            } else {
                2.0 * count[c] as f32 / total as f32 - 1.0
            };
        }
    }

    /// The map as the `HMAAC_TEAM_MAP` blocks the CP broadcasts at `(step, episode)`.
    pub fn blocks(&self, key: (u32, u32)) -> Vec<TeamMapBlock> {
        let mut blocks = Vec::new();
        self.blocks_into(key, &mut blocks);
        blocks
    }

    /// [`Self::blocks`] into `out` (replacing what it held, its allocation kept).
    pub fn blocks_into(&self, key: (u32, u32), out: &mut Vec<TeamMapBlock>) {
        map_blocks_into(
            &self.explored,
            &self.spec,
            msg::ids::Target::BROADCAST,
            key,
            out,
        );
    }

    /// [`Self::write`] into the last [`CONTEXT_DIMS`] values of `a_c` (nothing when shorter).
    pub fn write_tail(&self, agent: usize, a_c: &mut [f32]) {
        if let Some(start) = a_c.len().checked_sub(CONTEXT_DIMS) {
            self.write(agent, &mut a_c[start..]);
        }
    }
}

/// What a CP does with its [`TeamContext`], the one rule of the lab's CP and the
/// groundstation: `tail` writes the directions into the end of every `a_c` (`[net]
/// coord_context = "team_map"`), `share` broadcasts the map as blocks (`[net] share_team_map`).
#[derive(Debug, Clone)]
pub struct CpTeamMap {
    context: TeamContext,
    tail: bool,
    share: bool,
}

impl CpTeamMap {
    /// The CP's map for `agents` UAVs, or `None` when neither `tail` nor `share` wants one.
    pub fn new(
        task: &TaskConfig,
        agents: usize,
        tail: bool,
        share: bool,
    ) -> Result<Option<Self>, TeamContextError> {
        if !(tail || share) {
            return Ok(None);
        }
        Ok(Some(Self {
            context: TeamContext::new(task, agents)?,
            tail,
            share,
        }))
    }

    /// The map and the UAVs' last known cells.
    pub fn context(&self) -> &TeamContext {
        &self.context
    }

    /// The same, to [`TeamContext::observe`] into or reset.
    pub fn context_mut(&mut self) -> &mut TeamContext {
        &mut self.context
    }

    /// Completes UAV `agent`'s `a_c` from `mu_h`: the directions in its tail when `tail`.
    pub fn complete(&self, agent: usize, a_c: &mut [f32]) {
        if self.tail {
            self.context.write_tail(agent, a_c);
        }
    }

    /// The blocks to broadcast after step `(step, episode)` when `share` (else `None`).
    pub fn shared_blocks(&self, key: (u32, u32)) -> Option<Vec<TeamMapBlock>> {
        let mut blocks = Vec::new();
        self.shared_blocks_into(key, &mut blocks).then_some(blocks)
    }

    /// [`Self::shared_blocks`] into `out` (emptied when not `share`); whether `share`.
    pub fn shared_blocks_into(&self, key: (u32, u32), out: &mut Vec<TeamMapBlock>) -> bool {
        out.clear();
        if self.share {
            self.context.blocks_into(key, out);
        }
        self.share
    }
}

/// A team-map block of another area than the receiver's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("team map of a {got_rows} x {got_cols} area; this area is {rows} x {cols}")]
pub struct AreaMismatch {
    /// The block's area rows.
    pub got_rows: u16,
    /// The block's area columns.
    pub got_cols: u16,
    /// The receiver's rows.
    pub rows: u16,
    /// The receiver's columns.
    pub cols: u16,
}

/// `map` (of area `spec`) as `HMAAC_TEAM_MAP` blocks for `target` at `(step, episode)`: as many
/// rows per block as fit, south to north.
pub fn map_blocks(
    map: &ExploredMap,
    spec: &GridSpec,
    target: msg::ids::Target,
    key: (u32, u32),
) -> Vec<TeamMapBlock> {
    let mut blocks = Vec::new();
    map_blocks_into(map, spec, target, key, &mut blocks);
    blocks
}

/// [`map_blocks`] into `out` (replacing what it held, its allocation kept).
pub fn map_blocks_into(
    map: &ExploredMap,
    spec: &GridSpec,
    target: msg::ids::Target,
    key: (u32, u32),
    out: &mut Vec<TeamMapBlock>,
) {
    let (rows, cols) = (spec.rows(), spec.cols());
    let per = u16::from(TeamMapBlock::rows_per_block(cols));
    out.clear();
    out.extend((0..rows).step_by(usize::from(per)).filter_map(|start| {
        let n = u8::try_from(per.min(rows - start)).ok()?;
        let mut block = TeamMapBlock::new(target, key, (rows, cols), start, n).ok()?;
        for r in start..start + u16::from(n) {
            for c in 0..cols {
                if map.is_explored(Cell::new(i32::from(r), i32::from(c))) {
                    block.set(r, c);
                }
            }
        }
        Some(block)
    }));
}

/// Marks the cells `block` shows explored in `map` (of area `spec`); returns how many were new.
pub fn merge_block(
    map: &mut ExploredMap,
    spec: &GridSpec,
    block: &TeamMapBlock,
) -> Result<u32, AreaMismatch> {
    if (block.area_rows(), block.area_cols()) != (spec.rows(), spec.cols()) {
        return Err(AreaMismatch {
            got_rows: block.area_rows(),
            got_cols: block.area_cols(),
            rows: spec.rows(),
            cols: spec.cols(),
        });
    }
    let mut new = 0;
    let start = block.row_start();
    for r in start..start + u16::from(block.rows()) {
        for c in 0..spec.cols() {
            if block.get(r, c) {
                new += u32::from(map.mark(Cell::new(i32::from(r), i32::from(c))));
            }
        }
    }
    Ok(new)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::RawTaskConfig;
    use crate::observation::{ObservationBuilder, ObservationInput};
    use crate::sensor::EgoReading;
    use settings::load_str;

    fn task(extra: &str) -> TaskConfig {
        load_str::<RawTaskConfig>(extra, "task.toml").unwrap()
    }

    /// The observation of a UAV at the centre of `cell` with `own` explored and no obstacles.
    fn obs_at(task: &TaskConfig, cell: Cell, own: &ExploredMap) -> Vec<f32> {
        let builder = ObservationBuilder::new(task);
        let side = task.observation.grid_side;
        let reading = EgoReading::empty(side, cell).unwrap();
        let input = ObservationInput {
            position_ne_m: task.area.cell_center(cell),
            velocity_ne_m_s: [0.0; 2],
            heading_rad: 0.0,
            reading: &reading,
            own_map: own,
        };
        let mut out = vec![0.0; builder.layout().len()];
        builder.write(&input, &mut out).unwrap();
        out
    }

    #[test]
    fn the_map_is_the_union_of_the_windows_that_arrived() {
        let task = task("");
        let mut ctx = TeamContext::new(&task, 2).unwrap();
        let mut own = ExploredMap::new(&task.area);
        for col in 0..5 {
            own.mark(Cell::new(10, col));
        }
        // UAV 0 at (10, 4): its 7x7 window shows (10, 1..=4), not (10, 0) (4 columns west)
        assert!(ctx.observe(0, &obs_at(&task, Cell::new(10, 4), &own)));
        assert_eq!(ctx.cell(0), Some(Cell::new(10, 4)));
        assert_eq!(ctx.explored().count(), 4);
        assert!(!ctx.explored().is_explored(Cell::new(10, 0)));
        // a second UAV's window adds to it
        let mut other = ExploredMap::new(&task.area);
        other.mark(Cell::new(0, 19));
        assert!(ctx.observe(1, &obs_at(&task, Cell::new(0, 19), &other)));
        assert_eq!(ctx.explored().count(), 5);
        // wrong length, NaN position, agent out of range: nothing changes
        assert!(!ctx.observe(0, &[0.0; 3]));
        let mut bad = obs_at(&task, Cell::new(3, 3), &own);
        bad[SCALAR_NORTH] = f32::NAN;
        assert!(!ctx.observe(0, &bad));
        assert!(!ctx.observe(2, &obs_at(&task, Cell::new(3, 3), &own)));
        assert_eq!(ctx.cell(0), Some(Cell::new(10, 4)));
        ctx.reset();
        assert_eq!((ctx.explored().count(), ctx.cell(0)), (0, None));
    }

    #[test]
    fn the_values_point_at_the_unexplored_side() {
        let task = task("");
        let mut ctx = TeamContext::new(&task, 2).unwrap();
        // everything west of column 10 explored, reported by UAV 1 sweeping it
        let mut own = ExploredMap::new(&task.area);
        for row in 0..20 {
            for col in 0..10 {
                own.mark(Cell::new(row, col));
            }
        }
        for row in [3, 10, 17] {
            for col in [3, 6] {
                assert!(ctx.observe(1, &obs_at(&task, Cell::new(row, col), &own)));
            }
        }
        assert_eq!(ctx.explored().count(), 200);
        // UAV 0 at (10, 5), in the explored half, its own map empty
        assert!(ctx.observe(
            0,
            &obs_at(&task, Cell::new(10, 5), &ExploredMap::new(&task.area))
        ));
        let mut v = [0.0f32; CONTEXT_DIMS];
        ctx.write(0, &mut v);
        let [n, e, s, w, mn, me, ms, mw] = v;
        // nearest target east: (10, 10), 5 cells: 1 - 2 * 4 / 40
        assert!((e - 0.8).abs() < 1e-6, "{v:?}");
        // north and south only reach targets at the cone's far edge, west none
        assert!(n < e && s < e && w == -1.0, "{v:?}");
        assert!(me > mn && me > ms && mw == -1.0, "{v:?}");
        // a UAV never heard from gets zeros; write_tail fills the end of a_c
        let mut a_c = [9.0f32; 12];
        ctx.write_tail(0, &mut a_c);
        assert_eq!(&a_c[..4], &[9.0; 4]);
        assert_eq!(&a_c[4..], &v);
        let ctx2 = TeamContext::new(&task, 1).unwrap();
        ctx2.write(0, &mut v);
        assert_eq!(v, [0.0; CONTEXT_DIMS]);
        // once all is explored every value is -1
        ctx.explored = {
            let mut all = ExploredMap::new(&task.area);
            task.area.cells().for_each(|c| {
                all.mark(c);
            });
            all
        };
        ctx.write(0, &mut v);
        assert_eq!(v, [-1.0; CONTEXT_DIMS]);
    }

    #[test]
    fn a_map_goes_through_its_blocks_unchanged() {
        for (rows, cols) in [(20u16, 20u16), (1, 1), (300, 30), (7, 1000)] {
            let spec = GridSpec::new(rows, cols, 5.0).unwrap();
            let mut map = ExploredMap::new(&spec);
            for k in (0..spec.cell_count()).step_by(3) {
                map.mark(spec.cell_of_index(k));
            }
            let blocks = map_blocks(&map, &spec, msg::ids::Target::BROADCAST, (4, 2));
            let per = usize::from(TeamMapBlock::rows_per_block(cols));
            assert_eq!(
                blocks.len(),
                usize::from(rows).div_ceil(per),
                "{rows} x {cols}"
            );
            let mut back = ExploredMap::new(&spec);
            for b in &blocks {
                merge_block(&mut back, &spec, b).unwrap();
            }
            assert_eq!(back, map, "{rows} x {cols}");
            assert_eq!(merge_block(&mut back, &spec, &blocks[0]), Ok(0));
        }
        let spec = GridSpec::new(20, 20, 5.0).unwrap();
        let other = GridSpec::new(20, 21, 5.0).unwrap();
        let blocks = map_blocks(
            &ExploredMap::new(&other),
            &other,
            msg::ids::Target::BROADCAST,
            (0, 0),
        );
        assert!(merge_block(&mut ExploredMap::new(&spec), &spec, &blocks[0]).is_err());
    }

    #[test]
    fn the_cp_map_does_only_what_it_was_built_for() {
        let task = task("");
        assert!(CpTeamMap::new(&task, 2, false, false).unwrap().is_none());
        let obs = obs_at(&task, Cell::new(5, 5), &ExploredMap::new(&task.area));
        for (tail, share) in [(true, false), (false, true), (true, true)] {
            let mut cp = CpTeamMap::new(&task, 2, tail, share).unwrap().unwrap();
            assert!(cp.context_mut().observe(0, &obs));
            let mut a_c = [0.5f32; 10];
            cp.complete(0, &mut a_c);
            assert_eq!(a_c[2..] != [0.5; 8], tail, "tail {tail}");
            assert_eq!(a_c[..2], [0.5; 2]);
            assert_eq!(cp.shared_blocks((0, 0)).is_some(), share, "share {share}");
        }
    }

    #[test]
    fn configs_without_an_explored_world_grid_are_refused() {
        let paper = task("[observation]\nchannels = \"obstacles_only\"\n");
        assert_eq!(
            TeamContext::new(&paper, 1).unwrap_err(),
            TeamContextError::NoExploredChannel
        );
        let body = task("[observation]\nframe = \"body\"\ngrid_side = 7\n");
        assert_eq!(
            TeamContext::new(&body, 1).unwrap_err(),
            TeamContextError::BodyFrame
        );
        assert!(TeamContext::new(&task("[observation]\nchannels = \"full_coarse\"\n"), 1).is_ok());
    }
}
