//! The vehicle's parameter table: the PX4 parameters this autopilot uses, served by the MAVLink
//! parameter protocol (PARAM_REQUEST_LIST / _READ / PARAM_SET).
//!
//! Values are typed; on the wire PX4 encodes INT32 parameters bytewise (the bit pattern travels in
//! the float field), which the endpoint does. `_HASH_CHECK` is deliberately not a parameter:
//! answering it would send QGroundControl to a cache keyed only by system id.

/// A parameter value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// MAV_PARAM_TYPE_INT32.
    Int32(i32),
    /// MAV_PARAM_TYPE_REAL32.
    Real32(f32),
}

impl ParamValue {
    /// As a float, for the autopilot's own use.
    pub fn as_f64(self) -> f64 {
        match self {
            Self::Int32(v) => f64::from(v),
            Self::Real32(v) => f64::from(v),
        }
    }
}

/// One parameter: name (at most 16 characters), value and allowed range.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// PX4 name.
    pub name: &'static str,
    /// Current value.
    pub value: ParamValue,
    /// Smallest allowed value.
    pub min: f64,
    /// Largest allowed value.
    pub max: f64,
}

/// Why a PARAM_SET was not applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParamError {
    /// No parameter of that name.
    #[error("unknown parameter {0:?}")]
    Unknown(String),
    /// The value is outside the parameter's range or not finite.
    #[error("parameter {name} = {value} outside {min}..={max}")]
    OutOfRange {
        /// The parameter.
        name: &'static str,
        /// The rejected value.
        value: String,
        /// Lower bound.
        min: String,
        /// Upper bound.
        max: String,
    },
}

/// The parameter table, in a fixed order (indices are stable).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamTable {
    params: Vec<Param>,
}

/// Bounds for parameters whose real range is checked by their owner's validation (the
/// controller's): the table only rejects non-finite and absurd values.
pub const WIDE_RANGE: (f64, f64) = (-1.0e6, 1.0e6);

impl ParamTable {
    /// PX4's defaults for vehicle `system_id`.
    pub fn px4_defaults(system_id: u8) -> Self {
        use ParamValue::{Int32, Real32};
        let p = |name, value, min, max| Param {
            name,
            value,
            min,
            max,
        };
        Self {
            params: vec![
                p("COM_DISARM_LAND", Real32(2.0), -1.0, 20.0),
                p("COM_DISARM_PRFLT", Real32(10.0), -1.0, 60.0),
                p("COM_OBL_RC_ACT", Int32(0), 0.0, 7.0),
                p("COM_OF_LOSS_T", Real32(1.0), 0.0, 60.0),
                p("MAV_SYS_ID", Int32(i32::from(system_id)), 1.0, 255.0),
                p("MAV_TYPE", Int32(2), 0.0, 40.0),
                p("MIS_TAKEOFF_ALT", Real32(2.5), 0.0, 100.0),
                p("MPC_LAND_SPEED", Real32(0.7), 0.6, 3.0),
                p("MPC_TKO_SPEED", Real32(1.5), 1.0, 5.0),
                p("RTL_RETURN_ALT", Real32(30.0), 0.0, 150.0),
                p("SYS_AUTOSTART", Int32(10016), 0.0, 9_999_999.0),
            ],
        }
    }

    /// Appends a REAL32 parameter (e.g. a controller gain) if no parameter has that name.
    pub fn add_real32(&mut self, name: &'static str, value: f32, min: f64, max: f64) {
        if self.by_name(name).is_none() {
            self.params.push(Param {
                name,
                value: ParamValue::Real32(value),
                min,
                max,
            });
        }
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.params.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// The parameter at `index`.
    pub fn by_index(&self, index: usize) -> Option<&Param> {
        self.params.get(index)
    }

    /// `(index, parameter)` of `name`.
    pub fn by_name(&self, name: &str) -> Option<(usize, &Param)> {
        self.params.iter().enumerate().find(|(_, p)| p.name == name)
    }

    /// Current value of `name` as a float (the names used by the autopilot always exist).
    pub fn get(&self, name: &str) -> f64 {
        self.by_name(name)
            .map_or(f64::NAN, |(_, p)| p.value.as_f64())
    }

    /// Sets `name`, keeping its declared type; returns its index and stored value.
    pub fn set(
        &mut self,
        name: &str,
        value: ParamValue,
    ) -> Result<(usize, ParamValue), ParamError> {
        let (index, _) = self
            .by_name(name)
            .ok_or_else(|| ParamError::Unknown(name.to_owned()))?;
        let param = &mut self.params[index];
        let number = value.as_f64();
        if !number.is_finite() || number < param.min || number > param.max {
            return Err(ParamError::OutOfRange {
                name: param.name,
                value: number.to_string(),
                min: param.min.to_string(),
                max: param.max.to_string(),
            });
        }
        param.value = match (param.value, value) {
            (ParamValue::Int32(_), ParamValue::Int32(v)) => ParamValue::Int32(v),
            (ParamValue::Int32(_), ParamValue::Real32(v)) => ParamValue::Int32(v.round() as i32),
            (ParamValue::Real32(_), v) => ParamValue::Real32(v.as_f64() as f32),
        };
        Ok((index, param.value))
    }

    /// Every parameter in index order.
    pub fn iter(&self) -> impl Iterator<Item = &Param> {
        self.params.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_lookup() {
        let t = ParamTable::px4_defaults(3);
        assert_eq!(t.get("MIS_TAKEOFF_ALT"), 2.5);
        assert_eq!(t.get("MAV_SYS_ID"), 3.0);
        assert!(t.by_name("_HASH_CHECK").is_none());
        assert!(t.iter().all(|p| p.name.len() <= 16));
        let (i, p) = t.by_name("COM_OF_LOSS_T").unwrap();
        assert_eq!(t.by_index(i), Some(p));
    }

    #[test]
    fn set_keeps_type_and_checks_range() {
        let mut t = ParamTable::px4_defaults(1);
        assert_eq!(
            t.set("MIS_TAKEOFF_ALT", ParamValue::Real32(5.0)).unwrap().1,
            ParamValue::Real32(5.0)
        );
        assert_eq!(t.get("MIS_TAKEOFF_ALT"), 5.0);
        assert_eq!(
            t.set("COM_OBL_RC_ACT", ParamValue::Int32(4)).unwrap().1,
            ParamValue::Int32(4)
        );
        assert!(matches!(
            t.set("COM_OBL_RC_ACT", ParamValue::Int32(9)),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            t.set("MIS_TAKEOFF_ALT", ParamValue::Real32(f32::NAN)),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            t.set("NOPE", ParamValue::Int32(1)),
            Err(ParamError::Unknown(_))
        ));
    }
}
