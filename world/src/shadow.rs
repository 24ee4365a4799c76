//! Shadow zones: [`BuildingOcclusion`], the [`Occlusion`] the link model asks before each
//! UAV <-> CP message.
//!
//! A message is blocked when the straight segment between the UAV and the CP passes through the
//! interior of a building footprint ([`segment_crosses_interior`]): a UAV inside a footprint is
//! always shadowed, one whose path only grazes a corner or runs along a wall is not. Only
//! buildings block; trees and rubble (obstacles) do not. Heights are ignored (the paper's
//! buildings are taller than the 10 m flight altitude).

use msg::link::Occlusion;
use task::bits::BitGrid;
use task::grid::GridSpec;

use super::geometry::{RectNe, segment_crosses_interior};
use super::layout::Layout;

/// Building footprints that block the radio.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BuildingOcclusion {
    footprints: Vec<RectNe>,
}

impl BuildingOcclusion {
    /// Occlusion by the given footprints.
    pub fn new(footprints: Vec<RectNe>) -> Self {
        Self { footprints }
    }

    /// Occlusion by the buildings of a layout.
    pub fn from_layout(layout: &Layout) -> Self {
        let spec = layout.map.spec();
        Self::new(layout.buildings.iter().map(|b| b.rect(spec)).collect())
    }

    /// The footprints.
    pub fn footprints(&self) -> &[RectNe] {
        &self.footprints
    }

    /// The shadow zones of a CP at `cp_ne_m` over the area: bit `(row, col)` is set when a UAV at
    /// the centre of that cell cannot reach the CP (for drawing, and for tests).
    pub fn shadow_map(&self, spec: &GridSpec, cp_ne_m: [f64; 2]) -> BitGrid {
        let mut map = BitGrid::new(spec.rows().into(), spec.cols().into());
        for cell in spec.cells() {
            if self.is_blocked(spec.cell_center(cell), cp_ne_m) {
                map.set(cell.row, cell.col, true);
            }
        }
        map
    }
}

impl Occlusion for BuildingOcclusion {
    fn is_blocked(&self, uav_ne_m: [f64; 2], cp_ne_m: [f64; 2]) -> bool {
        self.footprints
            .iter()
            .any(|r| segment_crosses_interior(uav_ne_m, cp_ne_m, r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Scenario, WorldConfig};
    use crate::layout::generate;
    use crate::seeds::LayoutSeed;

    /// One 10 m x 10 m building at north 40..50, east 40..50; the CP due east at (45, 110).
    fn one_building() -> (BuildingOcclusion, [f64; 2]) {
        let b = RectNe {
            north_min: 40.0,
            north_max: 50.0,
            east_min: 40.0,
            east_max: 50.0,
        };
        (BuildingOcclusion::new(vec![b]), [45.0, 110.0])
    }

    #[test]
    fn segment_crossing_a_building_is_blocked() {
        let (occ, cp) = one_building();
        assert!(
            occ.is_blocked([45.0, 10.0], cp),
            "straight behind the building"
        );
        assert!(occ.is_blocked([50.0, 0.0], cp), "obliquely behind it");
        // Symmetric: the CP-to-UAV direction is the same segment.
        assert!(occ.is_blocked(cp, [45.0, 10.0]));
    }

    #[test]
    fn touching_a_corner_is_not_blocked() {
        let (occ, cp) = one_building();
        // Seen from the CP at (45, 110) the north-east corner (50, 50) is the building's
        // silhouette: the segment from (55, -10) to the CP passes exactly through it (its
        // midpoint) with the whole building on one side.
        assert!(!occ.is_blocked([55.0, -10.0], cp));
        assert!(
            occ.is_blocked([54.9, -10.0], cp),
            "a little lower: through the building"
        );
        assert!(
            !occ.is_blocked([0.0, 50.0], [100.0, 50.0]),
            "along the east wall"
        );
        assert!(
            !occ.is_blocked([40.0, 0.0], [40.0, 100.0]),
            "along the south wall"
        );
        // Nudged into the building: blocked.
        assert!(occ.is_blocked([40.01, 0.0], [40.01, 100.0]));
    }

    #[test]
    fn passing_beside_is_not_blocked() {
        let (occ, cp) = one_building();
        assert!(!occ.is_blocked([55.0, 10.0], [55.0, 110.0]), "north of it");
        assert!(
            !occ.is_blocked([45.0, 60.0], cp),
            "between the building and the CP"
        );
        assert!(!occ.is_blocked([20.0, 20.0], [30.0, 110.0]), "south of it");
        assert!(!BuildingOcclusion::default().is_blocked([45.0, 10.0], cp));
    }

    #[test]
    fn uav_inside_a_footprint_is_blocked() {
        let (occ, cp) = one_building();
        assert!(occ.is_blocked([45.0, 45.0], cp));
        assert!(
            occ.is_blocked([49.9, 40.1], [49.9, 40.1]),
            "even at the CP's own position"
        );
        assert!(
            !occ.is_blocked([50.0, 45.0], [60.0, 45.0]),
            "on the roof edge, pointing away"
        );
    }

    #[test]
    fn shadow_scenario_shadows_the_far_side_only() {
        let mut c = WorldConfig::default();
        c.layout.scenario = Scenario::ShadowZones;
        let layout = generate(&c, &GridSpec::DEFAULT, 6, LayoutSeed::Test(0)).unwrap();
        let occ = BuildingOcclusion::from_layout(&layout);
        assert_eq!(occ.footprints().len(), 4);
        let spec = layout.map.spec();
        let shadow = occ.shadow_map(spec, layout.cp_ne_m);
        // Behind (west of) the building at rows 4..7, cols 12..15, level with it: shadowed.
        assert_eq!(shadow.get(5, 10), Some(true));
        // Its own cells are inside the footprint: shadowed.
        assert_eq!(shadow.get(5, 13), Some(true));
        // Between the buildings and the CP (the east edge) nothing is shadowed.
        assert!((0..20).all(|row| shadow.get(row, 19) == Some(false)));
        // The street between the building rows, level with the CP, is clear.
        assert_eq!(shadow.get(10, 3), Some(false));
        let shadowed = shadow.count_ones();
        assert!(shadowed > 36 && shadowed < 200, "{shadowed} cells shadowed");
        // Every start cell (beside the CP) can talk to it.
        for i in 0..6 {
            assert!(!occ.is_blocked(layout.start_position(i).unwrap(), layout.cp_ne_m));
        }
    }
}
