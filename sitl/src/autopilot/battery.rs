//! A simple battery: a 4S lithium pack whose charge drains with the power the rotors draw.
//!
//! Current = idle current (when armed) + hover current scaled by (thrust / weight)^1.5 (rotor
//! power grows with thrust to the 3/2 in momentum theory); voltage falls linearly with the used
//! charge from full to empty cell voltage, minus the sag of the internal resistance.

/// Battery parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryParams {
    /// Capacity, mAh.
    pub capacity_mah: f64,
    /// Cells in series.
    pub cells: u8,
    /// Cell voltage when full, V.
    pub v_full_cell: f64,
    /// Cell voltage when empty, V.
    pub v_empty_cell: f64,
    /// Current drawn when armed with rotors idle, A.
    pub idle_current_a: f64,
    /// Current drawn in hover, A.
    pub hover_current_a: f64,
    /// Internal resistance of the pack, ohm.
    pub internal_resistance_ohm: f64,
}

impl Default for BatteryParams {
    fn default() -> Self {
        Self {
            capacity_mah: 5000.0,
            cells: 4,
            v_full_cell: 4.2,
            v_empty_cell: 3.5,
            idle_current_a: 0.5,
            hover_current_a: 18.0,
            internal_resistance_ohm: 0.02,
        }
    }
}

/// The battery's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Battery {
    params: BatteryParams,
    used_mah: f64,
    current_a: f64,
}

impl Battery {
    /// A full battery.
    pub fn new(params: BatteryParams) -> Self {
        Self {
            params,
            used_mah: 0.0,
            current_a: 0.0,
        }
    }

    /// Advances `dt_s` seconds with the rotors producing `thrust_over_weight` (0 when disarmed).
    pub fn step(&mut self, dt_s: f64, armed: bool, thrust_over_weight: f64) {
        self.current_a = if armed {
            self.params.idle_current_a
                + self.params.hover_current_a * thrust_over_weight.max(0.0).powf(1.5)
        } else {
            0.0
        };
        self.used_mah = (self.used_mah + self.current_a * dt_s / 3.6).min(self.params.capacity_mah);
    }

    /// Remaining charge, 0..=1.
    pub fn remaining(&self) -> f64 {
        1.0 - self.used_mah / self.params.capacity_mah
    }

    /// Pack voltage under the present load, V.
    pub fn voltage_v(&self) -> f64 {
        let cells = f64::from(self.params.cells);
        let open = self.params.v_empty_cell
            + (self.params.v_full_cell - self.params.v_empty_cell) * self.remaining();
        (open * cells - self.current_a * self.params.internal_resistance_ohm).max(0.0)
    }

    /// Present current, A.
    pub fn current_a(&self) -> f64 {
        self.current_a
    }

    /// Charge used so far, mAh.
    pub fn used_mah(&self) -> f64 {
        self.used_mah
    }

    /// Cells in series.
    pub fn cells(&self) -> u8 {
        self.params.cells
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_drains_at_the_hover_current() {
        let mut b = Battery::new(BatteryParams::default());
        assert!((b.voltage_v() - 16.8).abs() < 1e-9);
        for _ in 0..60_000 {
            b.step(1e-3, true, 1.0);
        }
        // one minute at 18.5 A is 308 mAh
        assert!(
            (b.used_mah() - 18.5 * 60.0 / 3.6).abs() < 0.1,
            "{}",
            b.used_mah()
        );
        assert!(b.voltage_v() < 16.8 && b.remaining() < 1.0);
        b.step(1.0, false, 0.0);
        assert_eq!(b.current_a(), 0.0);
    }
}
