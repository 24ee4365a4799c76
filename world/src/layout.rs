//! Seeded layouts: buildings, obstacles, start cells and victims on the area grid.
//!
//! [`generate`] draws one [`Layout`] from a [`LayoutSeed`], in this order (each step only uses
//! the cells the earlier ones left free, and the order of draws is fixed, so a seed always gives
//! the same layout):
//!
//! 1. **Buildings.** `random`: `buildings` rectangles with sides drawn in
//!    `building_min_cells..=building_max_cells`, placed uniformly where they do not overlap an
//!    earlier one (up to [`PLACEMENT_ATTEMPTS`] tries each, then an error rather than fewer
//!    buildings). `shadow_zones`: the four fixed buildings of [`shadow_zone_buildings`].
//! 2. **Start cells.** The `vehicles` free cells whose centres are nearest the CP (ties broken
//!    by row, then column): the swarm starts spaced one cell apart on the CP's side of the area,
//!    one UAV per cell centre. No key: it follows the CP.
//! 3. **Obstacles.** `round(obstacle_density * rows * cols)` cells drawn uniformly from the free
//!    cells that are not start cells.
//! 4. **Victims.** `victims` distinct cells drawn uniformly from the free cells left (never a
//!    start cell, never an obstacle or a building).
//!
//! Not enough room for any of these is a [`LayoutError`], never a silently smaller layout.

use task::grid::{Cell, CellKind, GridMap, GridSpec};

use super::config::{Scenario, WorldConfig};
use super::geometry::RectNe;
use super::seeds::{LayoutSeed, below, between};

/// Tries to place one random building before giving up.
pub const PLACEMENT_ATTEMPTS: u32 = 100;

/// A building: a rectangle of `rows x cols` cells from its south-west cell `origin`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Building {
    /// South-west cell.
    pub origin: Cell,
    /// North extent, cells.
    pub rows: u32,
    /// East extent, cells.
    pub cols: u32,
}

impl Building {
    /// Whether `cell` is part of the building.
    pub fn contains(&self, cell: Cell) -> bool {
        let (dr, dc) = (cell.row - self.origin.row, cell.col - self.origin.col);
        dr >= 0 && dc >= 0 && (dr as u32) < self.rows && (dc as u32) < self.cols
    }

    /// Its cells, row-major.
    pub fn cells(&self) -> impl Iterator<Item = Cell> + '_ {
        (0..self.rows as i32)
            .flat_map(move |r| (0..self.cols as i32).map(move |c| self.origin.offset(r, c)))
    }

    /// Its footprint in metres.
    pub fn rect(&self, spec: &GridSpec) -> RectNe {
        RectNe::from_cells(spec, self.origin, self.rows, self.cols)
    }

    fn overlaps(&self, other: &Building) -> bool {
        let (a, b) = (self.origin, other.origin);
        a.row < b.row + other.rows as i32
            && b.row < a.row + self.rows as i32
            && a.col < b.col + other.cols as i32
            && b.col < a.col + self.cols as i32
    }
}

/// One generated layout.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// The seed it came from.
    pub seed: LayoutSeed,
    /// The static map.
    pub map: GridMap,
    /// The buildings (their cells are [`CellKind::Building`] in `map`).
    pub buildings: Vec<Building>,
    /// Victim cells, distinct and free.
    pub victims: Vec<Cell>,
    /// Start cell of each vehicle (vehicle `i` starts at the centre of `starts[i]`).
    pub starts: Vec<Cell>,
    /// Coordination Point, `[north_m, east_m]`.
    pub cp_ne_m: [f64; 2],
}

impl Layout {
    /// Start position of vehicle `i`, `[north_m, east_m]`.
    pub fn start_position(&self, i: usize) -> Option<[f64; 2]> {
        self.starts.get(i).map(|&c| self.map.spec().cell_center(c))
    }
}

/// Why a layout could not be generated.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LayoutError {
    /// A random building found no free spot.
    #[error(
        "building {index} of {wanted} found no free spot in {PLACEMENT_ATTEMPTS} tries; \
         use fewer or smaller buildings or a larger area"
    )]
    BuildingsDoNotFit {
        /// 0-based index of the building that did not fit.
        index: u32,
        /// Buildings asked for.
        wanted: u32,
    },
    /// Too few free cells are left for something.
    #[error("{what} need {needed} free cells but only {free} are left")]
    NotEnoughFreeCells {
        /// What needed them: "vehicles", "obstacles" or "victims".
        what: &'static str,
        /// Cells needed.
        needed: usize,
        /// Cells available.
        free: usize,
    },
}

/// The four buildings of the shadow-zone scenario: a 2 x 2 block of square buildings with a
/// side of 15 % of the area (3 cells on the default grid), their south-west corners at 20 % and
/// 65 % of the rows and 30 % and 60 % of the columns, so streets run between them. With the CP
/// beside the area each building casts a shadow zone on its far side.
pub fn shadow_zone_buildings(spec: &GridSpec) -> Vec<Building> {
    let (rows, cols) = (u32::from(spec.rows()), u32::from(spec.cols()));
    let side = ((f64::from(rows.min(cols)) * 0.15).round() as u32).max(1);
    let at = |fraction: f64, extent: u32| {
        let start = (f64::from(extent) * fraction).round() as u32;
        start.min(extent.saturating_sub(side)) as i32
    };
    let mut buildings = Vec::with_capacity(4);
    for row_fraction in [0.2, 0.65] {
        for col_fraction in [0.3, 0.6] {
            buildings.push(Building {
                origin: Cell::new(at(row_fraction, rows), at(col_fraction, cols)),
                rows: side.min(rows),
                cols: side.min(cols),
            });
        }
    }
    buildings
}

/// The area's cells in the order step 2 of the module docs takes the start cells from: centre
/// nearest the CP first, ties by row, then column. It depends only on the area and the CP, so
/// a world that draws many layouts (one per episode) sorts the cells once.
#[derive(Debug, Clone, PartialEq)]
pub struct StartOrder {
    spec: GridSpec,
    cp_ne_m: [f64; 2],
    cells: Vec<Cell>,
}

impl StartOrder {
    /// The order of `spec`'s cells for a CP at `cp_ne_m`.
    pub fn new(spec: &GridSpec, cp_ne_m: [f64; 2]) -> Self {
        let mut keyed: Vec<(f64, Cell)> = Vec::with_capacity(spec.cell_count());
        for_each_cell(spec, |c, _| {
            let [n, e] = spec.cell_center(c);
            keyed.push(((n - cp_ne_m[0]).powi(2) + (e - cp_ne_m[1]).powi(2), c));
        });
        // A strict total order (cells are distinct), so the free cells taken in this order are
        // exactly the nearest ones, whatever subset of the area is free.
        keyed.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        Self {
            spec: *spec,
            cp_ne_m,
            cells: keyed.into_iter().map(|(_, c)| c).collect(),
        }
    }

    /// Whether it is the order for this area and CP (bit for bit).
    fn is_for(&self, spec: &GridSpec, cp_ne_m: [f64; 2]) -> bool {
        self.spec == *spec && self.cp_ne_m.map(f64::to_bits) == cp_ne_m.map(f64::to_bits)
    }
}

/// Draws the layout of `seed` for `vehicles` UAVs.
pub fn generate(
    config: &WorldConfig,
    spec: &GridSpec,
    vehicles: usize,
    seed: LayoutSeed,
) -> Result<Layout, LayoutError> {
    generate_in_order(
        &StartOrder::new(spec, config.cp_ne_m),
        config,
        spec,
        vehicles,
        seed,
    )
}

/// [`generate`] with the start order made beforehand (it is made again here if it is not the
/// one of `spec` and `config.cp_ne_m`).
pub fn generate_in_order(
    order: &StartOrder,
    config: &WorldConfig,
    spec: &GridSpec,
    vehicles: usize,
    seed: LayoutSeed,
) -> Result<Layout, LayoutError> {
    if !order.is_for(spec, config.cp_ne_m) {
        return generate(config, spec, vehicles, seed);
    }
    let mut rng = seed.layout_rng();
    let mut map = GridMap::new(*spec);
    let layout = &config.layout;

    // 1. Buildings.
    let buildings = match layout.scenario {
        Scenario::ShadowZones => shadow_zone_buildings(spec),
        Scenario::Random => {
            let (rows, cols) = (u32::from(spec.rows()), u32::from(spec.cols()));
            let (lo, hi) = layout.building_cells;
            let mut placed: Vec<Building> = Vec::with_capacity(layout.buildings as usize);
            for index in 0..layout.buildings {
                let mut spot = None;
                for _ in 0..PLACEMENT_ATTEMPTS {
                    let b_rows = between(&mut rng, lo, hi);
                    let b_cols = between(&mut rng, lo, hi);
                    if b_rows > rows || b_cols > cols {
                        continue;
                    }
                    let row0 = below(&mut rng, (rows - b_rows + 1) as usize) as i32;
                    let col0 = below(&mut rng, (cols - b_cols + 1) as usize) as i32;
                    let b = Building {
                        origin: Cell::new(row0, col0),
                        rows: b_rows,
                        cols: b_cols,
                    };
                    if !placed.iter().any(|p| p.overlaps(&b)) {
                        spot = Some(b);
                        break;
                    }
                }
                let wanted = layout.buildings;
                placed.push(spot.ok_or(LayoutError::BuildingsDoNotFit { index, wanted })?);
            }
            placed
        }
    };
    for b in &buildings {
        for c in b.cells() {
            map.set(c, CellKind::Building);
        }
    }

    // 2. Start cells: the free cells nearest the CP (ties by row, then column).
    let starts: Vec<Cell> = order
        .cells
        .iter()
        .copied()
        .filter(|&c| !map.is_blocked(c))
        .take(vehicles)
        .collect();
    if starts.len() < vehicles {
        return Err(LayoutError::NotEnoughFreeCells {
            what: "vehicles",
            needed: vehicles,
            free: starts.len(),
        });
    }
    let mut is_start = vec![false; spec.cell_count()];
    for c in &starts {
        if let Some(i) = spec.index(*c) {
            is_start[i] = true;
        }
    }
    // Free cells that are not start cells, row-major.
    let open = |map: &GridMap| -> Vec<Cell> {
        let kinds = map.kinds();
        let mut cells = Vec::with_capacity(spec.cell_count());
        for_each_cell(spec, |c, i| {
            if !kinds[i].is_blocked() && !is_start[i] {
                cells.push(c);
            }
        });
        cells
    };

    // 3. Obstacles.
    let obstacles = (layout.obstacle_density * spec.cell_count() as f64).round() as usize;
    for c in pick(&mut rng, open(&map), obstacles, "obstacles")? {
        map.set(c, CellKind::Obstacle);
    }

    // 4. Victims.
    let victims = pick(&mut rng, open(&map), layout.victims as usize, "victims")?;

    Ok(Layout {
        seed,
        map,
        buildings,
        victims,
        starts,
        cp_ne_m: config.cp_ne_m,
    })
}

/// Calls `f(cell, index)` for every cell of the area in row-major order (`index` its
/// [`GridSpec::index`]): the candidate lists are built with plain nested loops, which compile
/// to a tight loop where a filtered iterator chain over the cells did not.
fn for_each_cell(spec: &GridSpec, mut f: impl FnMut(Cell, usize)) {
    let (rows, cols) = (i32::from(spec.rows()), i32::from(spec.cols()));
    let mut index = 0;
    for row in 0..rows {
        for col in 0..cols {
            f(Cell::new(row, col), index);
            index += 1;
        }
    }
}

/// `count` cells drawn uniformly without replacement from `candidates` (a partial
/// Fisher-Yates shuffle), in the order drawn.
fn pick(
    rng: &mut impl rand::Rng,
    mut candidates: Vec<Cell>,
    count: usize,
    what: &'static str,
) -> Result<Vec<Cell>, LayoutError> {
    let n = candidates.len();
    if n < count {
        return Err(LayoutError::NotEnoughFreeCells {
            what,
            needed: count,
            free: n,
        });
    }
    for i in 0..count {
        let j = i + below(rng, n - i);
        candidates.swap(i, j);
    }
    candidates.truncate(count);
    Ok(candidates)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{LayoutConfig, WorldConfig};

    fn config(scenario: Scenario) -> WorldConfig {
        let mut c = WorldConfig::default();
        c.layout.scenario = scenario;
        c
    }

    #[test]
    fn same_seed_same_layout_different_seeds_differ() {
        let c = config(Scenario::Random);
        let spec = GridSpec::DEFAULT;
        let a = generate(&c, &spec, 6, LayoutSeed::Train(3)).unwrap();
        let b = generate(&c, &spec, 6, LayoutSeed::Train(3)).unwrap();
        assert_eq!(a, b);
        let others = [
            LayoutSeed::Train(4),
            LayoutSeed::Test(3),
            LayoutSeed::Test(4),
        ];
        for seed in others {
            let other = generate(&c, &spec, 6, seed).unwrap();
            assert_ne!(a.map, other.map, "{seed}");
            assert_ne!(a.victims, other.victims, "{seed}");
        }
    }

    #[test]
    fn training_and_test_layouts_never_coincide() {
        let c = config(Scenario::Random);
        let spec = GridSpec::DEFAULT;
        let maps = |seeds: &mut dyn Iterator<Item = LayoutSeed>| -> Vec<(GridMap, Vec<Cell>)> {
            seeds
                .map(|s| {
                    let l = generate(&c, &spec, 6, s).unwrap();
                    (l.map, l.victims)
                })
                .collect()
        };
        let train = maps(&mut (0..50).map(LayoutSeed::Train));
        let test = maps(&mut (0..50).map(LayoutSeed::Test));
        for t in &test {
            assert!(!train.contains(t));
        }
    }

    #[test]
    fn victims_only_on_free_cells_and_counts_are_exact() {
        let c = config(Scenario::Random);
        let spec = GridSpec::DEFAULT;
        for k in 0..30 {
            let l = generate(&c, &spec, 6, LayoutSeed::Train(k)).unwrap();
            assert_eq!(l.victims.len(), 10);
            let mut distinct = l.victims.clone();
            distinct.sort_unstable();
            distinct.dedup();
            assert_eq!(distinct.len(), 10, "distinct victim cells");
            for v in &l.victims {
                assert_eq!(l.map.kind(*v), Some(CellKind::Free), "victim on {v:?}");
                assert!(!l.starts.contains(v), "no victim under a start");
            }
            assert_eq!(l.map.count(CellKind::Obstacle), 20);
            assert_eq!(l.buildings.len(), 2);
            let building_cells: u32 = l.buildings.iter().map(|b| b.rows * b.cols).sum();
            assert_eq!(l.map.count(CellKind::Building), building_cells as usize);
            for s in &l.starts {
                assert_eq!(l.map.kind(*s), Some(CellKind::Free));
            }
        }
    }

    #[test]
    fn starts_are_the_free_cells_nearest_the_cp() {
        let c = config(Scenario::Random);
        let spec = GridSpec::DEFAULT;
        let l = generate(&c, &spec, 6, LayoutSeed::Test(0)).unwrap();
        let d = |cell: Cell| {
            let [n, e] = spec.cell_center(cell);
            (n - 50.0).powi(2) + (e - 110.0).powi(2)
        };
        let worst_start = l.starts.iter().map(|&s| d(s)).fold(0.0, f64::max);
        // Obstacles and victims are drawn after the starts, so every non-building cell was a
        // candidate: none of the others is nearer the CP.
        for cell in spec.cells() {
            if !l.starts.contains(&cell) && l.map.kind(cell) != Some(CellKind::Building) {
                assert!(d(cell) >= worst_start, "{cell:?}");
            }
        }
        // Without buildings: CP at (50, 110) m is level with rows 9 and 10, beside column 19;
        // ties (7, 19), (9, 18) at 312.5 m^2 go by row.
        let mut open = c;
        open.layout.buildings = 0;
        let l2 = generate(&open, &spec, 6, LayoutSeed::Test(0)).unwrap();
        let expected = [(9, 19), (10, 19), (8, 19), (11, 19), (7, 19), (9, 18)];
        assert_eq!(l2.starts, expected.map(|(r, c)| Cell::new(r, c)).to_vec());
        assert_eq!(l.start_position(0), Some(spec.cell_center(l.starts[0])));
        assert_eq!(l.start_position(6), None);
    }

    #[test]
    fn shadow_zone_scenario_has_four_fixed_buildings() {
        let c = config(Scenario::ShadowZones);
        let spec = GridSpec::DEFAULT;
        let a = generate(&c, &spec, 6, LayoutSeed::Train(0)).unwrap();
        let b = generate(&c, &spec, 6, LayoutSeed::Train(1)).unwrap();
        assert_eq!(
            a.buildings, b.buildings,
            "buildings do not depend on the seed"
        );
        assert_ne!(a.victims, b.victims, "victims do");
        assert_eq!(a.buildings.len(), 4);
        assert_eq!(
            a.buildings[0],
            Building {
                origin: Cell::new(4, 6),
                rows: 3,
                cols: 3
            }
        );
        assert_eq!(a.buildings[3].origin, Cell::new(13, 12));
        assert_eq!(a.map.count(CellKind::Building), 36);
        for (i, x) in a.buildings.iter().enumerate() {
            for y in &a.buildings[i + 1..] {
                assert!(!x.overlaps(y));
            }
        }
    }

    /// The start cells taken in the precomputed order are the nearest free cells, sorted, as a
    /// sort of the free cells alone gives them: for CPs inside, beside and far from the area,
    /// on both scenarios, with a world-cached order and a fresh one.
    #[test]
    fn starts_are_the_nearest_free_cells() {
        let spec = GridSpec::DEFAULT;
        for scenario in [Scenario::Random, Scenario::ShadowZones] {
            for cp in [[50.0, 110.0], [50.0, 50.0], [-300.0, 12.5], [0.0, 0.0]] {
                let mut c = config(scenario);
                c.cp_ne_m = cp;
                let order = StartOrder::new(&spec, cp);
                for k in 0..30 {
                    let seed = LayoutSeed::Train(k);
                    let l = generate_in_order(&order, &c, &spec, 9, seed).unwrap();
                    assert_eq!(l, generate(&c, &spec, 9, seed).unwrap());
                    let mut free: Vec<(f64, Cell)> = spec
                        .cells()
                        .filter(|&cell| !l.buildings.iter().any(|b| b.contains(cell)))
                        .map(|cell| {
                            let [n, e] = spec.cell_center(cell);
                            ((n - cp[0]).powi(2) + (e - cp[1]).powi(2), cell)
                        })
                        .collect();
                    free.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                    let nearest: Vec<Cell> = free.iter().take(9).map(|&(_, c)| c).collect();
                    assert_eq!(l.starts, nearest, "{scenario:?} cp {cp:?} seed {k}");
                }
                // An order made for another CP is not used.
                let other = StartOrder::new(&spec, [cp[0] + 1.0, cp[1]]);
                let seed = LayoutSeed::Test(3);
                assert_eq!(
                    generate_in_order(&other, &c, &spec, 9, seed).unwrap(),
                    generate(&c, &spec, 9, seed).unwrap()
                );
            }
        }
    }

    #[test]
    fn impossible_layouts_are_errors() {
        let spec = GridSpec::new(4, 4, 5.0).unwrap();
        let mut c = WorldConfig::default();
        c.layout = LayoutConfig {
            buildings: 3,
            building_cells: (3, 3),
            ..c.layout
        };
        assert_eq!(
            generate(&c, &spec, 1, LayoutSeed::Train(0)),
            Err(LayoutError::BuildingsDoNotFit {
                index: 1,
                wanted: 3
            })
        );
        c.layout.buildings = 0;
        c.layout.victims = 20;
        assert!(matches!(
            generate(&c, &spec, 1, LayoutSeed::Train(0)),
            Err(LayoutError::NotEnoughFreeCells {
                what: "victims",
                ..
            })
        ));
        assert!(matches!(
            generate(&c, &spec, 17, LayoutSeed::Train(0)),
            Err(LayoutError::NotEnoughFreeCells {
                what: "vehicles",
                needed: 17,
                free: 16
            })
        ));
    }
}
