//! Messages a UAV sends to the Coordination Point: its observation and its coordination gradient.

use crate::checks;
use crate::dialect::hmaac::{HMAAC_COORDINATION_GRADIENT_DATA, HMAAC_OBSERVATION_DATA};
use crate::error::MsgError;
use crate::grid::PackedGrid;
use crate::ids::{Target, VehicleId};

/// Largest number of continuous observation terms in one upload.
pub const MAX_OBSERVATION_SCALARS: usize = 8;
/// Observation layout versions this build understands.
pub const SUPPORTED_OBSERVATION_LAYOUTS: std::ops::RangeInclusive<u8> = 2..=2;
/// Largest coordination-action dimension k.
pub const MAX_COORDINATION_DIM: usize = 16;

const OBS: &str = "HMAAC_OBSERVATION";
const GRAD: &str = "HMAAC_COORDINATION_GRADIENT";

/// Observation `o_i` of one UAV at one step (`HMAAC_OBSERVATION`).
///
/// The observation vector is `scalars` followed by the grid cells as 0/1 in bit order
/// ([`PackedGrid`]); layout version 2 is documented in `dialect/hmaac.xml`.
#[derive(Debug, PartialEq)]
pub struct Observation {
    /// The Coordination Point.
    pub target: Target,
    /// Decision step inside the episode.
    pub step: u32,
    /// Episode counter.
    pub episode: u32,
    /// The observing vehicle.
    pub vehicle: VehicleId,
    /// Layout version (1).
    pub layout: u8,
    /// Continuous terms, at most 8, each finite in -4..=4.
    pub scalars: Vec<f32>,
    /// Categorical ego grid.
    pub grid: PackedGrid,
}

impl Clone for Observation {
    fn clone(&self) -> Self {
        Self {
            scalars: self.scalars.clone(),
            ..*self
        }
    }

    /// Field by field, keeping `self`'s scalar buffer (no allocation once it is large enough).
    fn clone_from(&mut self, source: &Self) {
        self.target = source.target;
        self.step = source.step;
        self.episode = source.episode;
        self.vehicle = source.vehicle;
        self.layout = source.layout;
        self.scalars.clone_from(&source.scalars);
        self.grid = source.grid;
    }
}

impl Observation {
    /// Length of the flat observation vector (`scalars` + grid cells).
    pub fn vector_len(&self) -> usize {
        self.scalars.len() + self.grid.cell_count()
    }

    /// Writes the flat observation vector into `out` (which must hold [`Self::vector_len`] values);
    /// returns the number of values written.
    pub fn write_vector(&self, out: &mut [f32]) -> usize {
        let n = self.scalars.len().min(out.len());
        out[..n].copy_from_slice(&self.scalars[..n]);
        n + self.grid.write_values(&mut out[n..])
    }
}

fn check_layout(layout: u8) -> Result<u8, MsgError> {
    if SUPPORTED_OBSERVATION_LAYOUTS.contains(&layout) {
        Ok(layout)
    } else {
        Err(checks::out_of_range(OBS, "layout", layout, "2..=2"))
    }
}

/// The checked parts of an `HMAAC_OBSERVATION`: scalars used, vehicle, layout, grid.
fn check_observation(
    w: &HMAAC_OBSERVATION_DATA,
) -> Result<(usize, VehicleId, u8, PackedGrid), MsgError> {
    let used = usize::from(checks::count(
        OBS,
        "scalar_count",
        w.scalar_count.into(),
        0,
        MAX_OBSERVATION_SCALARS,
        "0..=8",
    )?);
    checks::floats(
        OBS,
        "scalars",
        &w.scalars,
        used,
        Some((-4.0, 4.0)),
        "finite, -4..=4",
    )?;
    Ok((
        used,
        VehicleId::from_wire(OBS, "vehicle", w.vehicle)?,
        check_layout(w.layout)?,
        PackedGrid::from_wire(OBS, "grid_side", w.grid_side, w.grid_channels, w.grid)?,
    ))
}

impl Observation {
    /// Reads the wire message `w` into `self` after the same checks as `try_from`, reusing the
    /// scalar buffer (no allocation once it is large enough); on error `self` is unchanged.
    pub fn read_wire(&mut self, w: &HMAAC_OBSERVATION_DATA) -> Result<(), MsgError> {
        let checked = check_observation(w)?;
        let mut scalars = std::mem::take(&mut self.scalars);
        scalars.clear();
        *self = Self::from_checked(w, checked, scalars);
        Ok(())
    }

    /// The observation of a checked `w`, its scalars appended to `scalars`.
    fn from_checked(
        w: &HMAAC_OBSERVATION_DATA,
        (used, vehicle, layout, grid): (usize, VehicleId, u8, PackedGrid),
        mut scalars: Vec<f32>,
    ) -> Self {
        scalars.extend_from_slice(&w.scalars[..used]);
        Self {
            target: Target {
                system: w.target_system,
                component: w.target_component,
            },
            step: w.step,
            episode: w.episode,
            vehicle,
            layout,
            scalars,
            grid,
        }
    }
}

impl TryFrom<&HMAAC_OBSERVATION_DATA> for Observation {
    type Error = MsgError;

    fn try_from(w: &HMAAC_OBSERVATION_DATA) -> Result<Self, MsgError> {
        let checked = check_observation(w)?;
        Ok(Self::from_checked(
            w,
            checked,
            Vec::with_capacity(checked.0),
        ))
    }
}

impl TryFrom<&Observation> for HMAAC_OBSERVATION_DATA {
    type Error = MsgError;

    fn try_from(o: &Observation) -> Result<Self, MsgError> {
        let scalar_count = checks::count(
            OBS,
            "scalar_count",
            o.scalars.len(),
            0,
            MAX_OBSERVATION_SCALARS,
            "0..=8",
        )?;
        checks::floats(
            OBS,
            "scalars",
            &o.scalars,
            o.scalars.len(),
            Some((-4.0, 4.0)),
            "finite, -4..=4",
        )?;
        Ok(Self {
            step: o.step,
            episode: o.episode,
            scalars: checks::padded(&o.scalars),
            target_system: o.target.system,
            target_component: o.target.component,
            vehicle: o.vehicle.as_u8(),
            layout: check_layout(o.layout)?,
            scalar_count,
            grid_side: o.grid.side(),
            grid_channels: o.grid.channels(),
            grid: *o.grid.bytes(),
        })
    }
}

/// `dQ_i/da_c` for the coordination action a UAV acted on at `step` (`HMAAC_COORDINATION_GRADIENT`).
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinationGradient {
    /// The Coordination Point.
    pub target: Target,
    /// Step whose coordination action this gradient belongs to.
    pub step: u32,
    /// Episode counter.
    pub episode: u32,
    /// The sending vehicle.
    pub vehicle: VehicleId,
    /// The gradient, 1..=16 finite values.
    pub gradient: Vec<f32>,
}

/// The checked parts of an `HMAAC_COORDINATION_GRADIENT`: values used, vehicle.
fn check_gradient(w: &HMAAC_COORDINATION_GRADIENT_DATA) -> Result<(usize, VehicleId), MsgError> {
    let used = usize::from(checks::count(
        GRAD,
        "count",
        w.count.into(),
        1,
        MAX_COORDINATION_DIM,
        "1..=16",
    )?);
    checks::floats(
        GRAD,
        "gradient",
        &w.gradient,
        used,
        None,
        "any finite value",
    )?;
    Ok((used, VehicleId::from_wire(GRAD, "vehicle", w.vehicle)?))
}

impl CoordinationGradient {
    /// Reads the wire message `w` into `self` after the same checks as `try_from`, reusing the
    /// gradient buffer; on error `self` is unchanged.
    pub fn read_wire(&mut self, w: &HMAAC_COORDINATION_GRADIENT_DATA) -> Result<(), MsgError> {
        let checked = check_gradient(w)?;
        let mut gradient = std::mem::take(&mut self.gradient);
        gradient.clear();
        *self = Self::from_checked(w, checked, gradient);
        Ok(())
    }

    /// The gradient of a checked `w`, its values appended to `gradient`.
    fn from_checked(
        w: &HMAAC_COORDINATION_GRADIENT_DATA,
        (used, vehicle): (usize, VehicleId),
        mut gradient: Vec<f32>,
    ) -> Self {
        gradient.extend_from_slice(&w.gradient[..used]);
        Self {
            target: Target {
                system: w.target_system,
                component: w.target_component,
            },
            step: w.step,
            episode: w.episode,
            vehicle,
            gradient,
        }
    }
}

impl TryFrom<&HMAAC_COORDINATION_GRADIENT_DATA> for CoordinationGradient {
    type Error = MsgError;

    fn try_from(w: &HMAAC_COORDINATION_GRADIENT_DATA) -> Result<Self, MsgError> {
        let checked = check_gradient(w)?;
        Ok(Self::from_checked(
            w,
            checked,
            Vec::with_capacity(checked.0),
        ))
    }
}

impl TryFrom<&CoordinationGradient> for HMAAC_COORDINATION_GRADIENT_DATA {
    type Error = MsgError;

    fn try_from(g: &CoordinationGradient) -> Result<Self, MsgError> {
        let count = checks::count(
            GRAD,
            "count",
            g.gradient.len(),
            1,
            MAX_COORDINATION_DIM,
            "1..=16",
        )?;
        checks::floats(
            GRAD,
            "gradient",
            &g.gradient,
            g.gradient.len(),
            None,
            "any finite value",
        )?;
        Ok(Self {
            step: g.step,
            episode: g.episode,
            gradient: checks::padded(&g.gradient),
            target_system: g.target.system,
            target_component: g.target.component,
            vehicle: g.vehicle.as_u8(),
            count,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::strategies;
    use proptest::prelude::*;

    proptest! {
        /// Reading a wire message into an existing value gives what decoding it gives, and a
        /// refused one leaves the value as it was.
        #[test]
        fn read_wire_is_try_from_in_place(
            a in strategies::observation(),
            b in strategies::observation(),
            g in strategies::gradient(),
            h in strategies::gradient(),
        ) {
            let mut held = a.clone();
            let wire = HMAAC_OBSERVATION_DATA::try_from(&b).unwrap();
            held.read_wire(&wire).unwrap();
            prop_assert_eq!(&held, &Observation::try_from(&wire).unwrap());
            prop_assert_eq!(&held, &b);
            let mut bad = wire.clone();
            bad.scalar_count = 9;
            prop_assert!(held.read_wire(&bad).is_err());
            prop_assert_eq!(&held, &b);

            let mut held = g.clone();
            let wire = HMAAC_COORDINATION_GRADIENT_DATA::try_from(&h).unwrap();
            held.read_wire(&wire).unwrap();
            prop_assert_eq!(&held, &h);
            let mut bad = wire.clone();
            bad.gradient[0] = f32::NAN;
            prop_assert!(held.read_wire(&bad).is_err());
            prop_assert_eq!(&held, &h);
        }
    }
}
