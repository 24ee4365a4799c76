//! Victims and the detector that looks for them: [`Victims`] (where they are, which the team
//! has found) and [`Detector`] (the stand-in for the paper's YOLOv4: misses and false alarms).
//!
//! Every step, each UAV's detector looks at each cell of its camera footprint and draws exactly
//! one uniform `u` per cell, in the UAV order then the footprint's row-major order, whatever it
//! sees (common random numbers: the draws do not shift when a victim moves or is found). A cell
//! with a victim is reported when `u >= miss_probability`; a victim-free cell is reported (a
//! false alarm) when `u < false_alarm_probability`; a footprint cell outside the area uses its
//! draw and reports nothing. A report of a true victim nobody has found yet is a *new* victim
//! (+5 for the UAV that reported it, the first in UAV order when several do in one step).

use rand_chacha::ChaCha8Rng;
use task::grid::{Cell, GridSpec};

use super::config::DetectorConfig;
use super::seeds::unit;

const NO_VICTIM: u32 = u32::MAX;

/// Where the victims are and which have been found.
#[derive(Debug, Clone, PartialEq)]
pub struct Victims {
    spec: GridSpec,
    cells: Vec<Cell>,
    at: Vec<u32>,
    found: Vec<bool>,
    found_count: u32,
}

impl Victims {
    /// Victims at `cells` (distinct cells of the area; others are ignored), none found.
    pub fn new(spec: &GridSpec, cells: &[Cell]) -> Self {
        let mut at = vec![NO_VICTIM; spec.cell_count()];
        let mut kept = Vec::with_capacity(cells.len());
        for &c in cells {
            if let Some(i) = spec.index(c)
                && at[i] == NO_VICTIM
            {
                at[i] = kept.len() as u32;
                kept.push(c);
            }
        }
        Self {
            spec: *spec,
            found: vec![false; kept.len()],
            cells: kept,
            at,
            found_count: 0,
        }
    }

    /// The victim in `cell`, by index.
    pub fn at(&self, cell: Cell) -> Option<usize> {
        let i = self.spec.index(cell)?;
        (self.at[i] != NO_VICTIM).then_some(self.at[i] as usize)
    }

    /// Victim cells, by index.
    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    /// Number of victims.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Whether victim `i` has been found.
    pub fn is_found(&self, i: usize) -> bool {
        self.found.get(i).copied().unwrap_or(false)
    }

    /// Marks victim `i` found; `true` if it was not before.
    pub fn mark_found(&mut self, i: usize) -> bool {
        match self.found.get_mut(i) {
            Some(f) if !*f => {
                *f = true;
                self.found_count += 1;
                true
            }
            _ => false,
        }
    }

    /// Victims found so far.
    pub fn found_count(&self) -> u32 {
        self.found_count
    }

    /// Forgets what was found.
    pub fn reset_found(&mut self) {
        self.found.fill(false);
        self.found_count = 0;
    }
}

/// The detector's seeded noise.
#[derive(Debug, Clone)]
pub struct Detector {
    config: DetectorConfig,
    rng: ChaCha8Rng,
}

impl Detector {
    /// A detector drawing from `rng`.
    pub fn new(config: DetectorConfig, rng: ChaCha8Rng) -> Self {
        Self { config, rng }
    }

    /// Looks at one footprint cell: `Some(true)` cell in the area holding a victim, `Some(false)`
    /// a victim-free area cell, `None` outside the area. Returns whether it reports a victim.
    /// Always makes exactly one draw.
    pub fn looks(&mut self, cell: Option<bool>) -> bool {
        let u = unit(&mut self.rng);
        match cell {
            Some(true) => u >= self.config.miss_probability,
            Some(false) => u < self.config.false_alarm_probability,
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeds::{EpisodeSeed, LayoutSeed};

    #[test]
    fn victims_are_indexed_by_cell_and_found_once() {
        let spec = GridSpec::DEFAULT;
        let mut v = Victims::new(
            &spec,
            &[
                Cell::new(1, 2),
                Cell::new(1, 2),
                Cell::new(30, 0),
                Cell::new(5, 5),
            ],
        );
        assert_eq!(
            v.len(),
            2,
            "duplicates and cells outside the area are dropped"
        );
        assert_eq!(v.at(Cell::new(1, 2)), Some(0));
        assert_eq!(v.at(Cell::new(5, 5)), Some(1));
        assert_eq!(v.at(Cell::new(0, 0)), None);
        assert!(v.mark_found(1));
        assert!(!v.mark_found(1));
        assert!(!v.mark_found(7));
        assert_eq!(v.found_count(), 1);
        v.reset_found();
        assert_eq!(v.found_count(), 0);
        assert!(!v.is_found(1));
    }

    #[test]
    fn detector_rates_match_the_probabilities() {
        let config = DetectorConfig {
            miss_probability: 0.2,
            false_alarm_probability: 0.05,
        };
        let rng = EpisodeSeed::new(LayoutSeed::Train(0), 1).detector_rng();
        let mut d = Detector::new(config, rng);
        let n = 20_000;
        let hits = (0..n).filter(|_| d.looks(Some(true))).count() as f64 / n as f64;
        let alarms = (0..n).filter(|_| d.looks(Some(false))).count() as f64 / n as f64;
        assert!((hits - 0.8).abs() < 0.02, "{hits}");
        assert!((alarms - 0.05).abs() < 0.01, "{alarms}");
        assert!((0..100).all(|_| !d.looks(None)));
        let perfect = DetectorConfig {
            miss_probability: 0.0,
            false_alarm_probability: 0.0,
        };
        let mut d = Detector::new(
            perfect,
            EpisodeSeed::new(LayoutSeed::Test(0), 0).detector_rng(),
        );
        assert!((0..1000).all(|_| d.looks(Some(true)) && !d.looks(Some(false))));
    }
}
