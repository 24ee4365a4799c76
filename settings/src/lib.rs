//! Loading TOML configuration: the one path every process uses (and `policy`, which links no
//! MAVLink). Every crate's `config` module builds on it.
//!
//! Config is read in two stages (the ripgrep "low args / high args" shape):
//! 1. a `Raw*` struct is deserialized with serde, `deny_unknown_fields` on every struct, and
//!    `#[serde(default)]` so that a *missing* key takes its documented default;
//! 2. [`Validate::validate`] turns it into the typed config once (durations, checked ranges).
//!
//! An *invalid* value is never replaced by a default: it is an error that names the file, the
//! dotted key and the allowed range ([`ConfigError::Invalid`]). Unknown keys and type mismatches
//! come from the TOML parser with the key and the line ([`ConfigError::Parse`]).

use std::fmt::Display;
use std::ops::RangeInclusive;
use std::path::Path;

use serde::de::DeserializeOwned;

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("reading config {file}: {error}")]
    Read {
        /// The file that was asked for.
        file: String,
        /// The I/O error (shown in the message, so not chained as a source).
        error: std::io::Error,
    },
    /// The TOML is malformed, has an unknown key or a value of the wrong type.
    #[error("config {file}: {error}")]
    Parse {
        /// The file (or the name of the embedded default).
        file: String,
        /// The parser's error, which names the key and the line (shown in the message).
        error: Box<toml::de::Error>,
    },
    /// A value is outside its allowed range or contradicts another value.
    #[error("config {file}: {invalid}")]
    Invalid {
        /// The file (or the name of the embedded default).
        file: String,
        /// The offending key and what it allows.
        invalid: InvalidValue,
    },
}

/// One rejected value: its dotted key, what was given and what is allowed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("key `{key}` = {value} is invalid; allowed: {allowed}")]
pub struct InvalidValue {
    /// Dotted key path, e.g. `uplink.loss_probability`.
    pub key: String,
    /// The value as given.
    pub value: String,
    /// A human-readable description of the allowed values, e.g. `0 ..= 1`.
    pub allowed: String,
}

impl InvalidValue {
    /// A rejected value.
    pub fn new(key: impl Into<String>, value: impl Display, allowed: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// Prefixes the key with the table it sits in (`within("radio")` turns `seed` into `radio.seed`).
    #[must_use]
    pub fn within(mut self, table: &str) -> Self {
        self.key = format!("{table}.{}", self.key);
        self
    }
}

/// Raw (deserialized) config that can be checked into its typed form.
pub trait Validate {
    /// The typed, checked configuration.
    type Valid;
    /// Checks every value once; the error names the offending key relative to this table.
    fn validate(self) -> Result<Self::Valid, InvalidValue>;
}

/// Checks that `value` lies in `range` (for floats this also rejects NaN, which compares false).
pub fn check_range<T>(key: &str, value: T, range: RangeInclusive<T>) -> Result<T, InvalidValue>
where
    T: PartialOrd + Display + Copy,
{
    if range.contains(&value) {
        Ok(value)
    } else {
        Err(InvalidValue::new(
            key,
            value,
            format!("{} ..= {}", range.start(), range.end()),
        ))
    }
}

/// Parses a UDP address such as `127.0.0.1:14600`.
pub fn socket_addr(key: &str, value: &str) -> Result<std::net::SocketAddr, InvalidValue> {
    value.parse().map_err(|_| {
        InvalidValue::new(
            key,
            format!("{value:?}"),
            "an IP address and port, e.g. \"127.0.0.1:14600\"",
        )
    })
}

/// Parses and validates a config held in memory; `name` is used in errors (a path or
/// `"embedded config/sitl.toml"`).
pub fn load_str<R>(text: &str, name: &str) -> Result<R::Valid, ConfigError>
where
    R: DeserializeOwned + Validate,
{
    let raw: R = toml::from_str(text).map_err(|error| ConfigError::Parse {
        file: name.to_owned(),
        error: Box::new(error),
    })?;
    raw.validate().map_err(|invalid| ConfigError::Invalid {
        file: name.to_owned(),
        invalid,
    })
}

/// Reads, parses and validates a config file.
pub fn load_file<R>(path: &Path) -> Result<R::Valid, ConfigError>
where
    R: DeserializeOwned + Validate,
{
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Read {
        file: name.clone(),
        error,
    })?;
    load_str::<R>(&text, &name)
}

/// Loads `path`, or, when it is `None`, the binary's embedded default `embedded` (named
/// `embedded_name` in errors): the one way every binary picks its config.
pub fn load_or_embedded<R>(
    path: Option<&Path>,
    embedded: &str,
    embedded_name: &str,
) -> Result<R::Valid, ConfigError>
where
    R: DeserializeOwned + Validate,
{
    match path {
        Some(p) => load_file::<R>(p),
        None => load_str::<R>(embedded, embedded_name),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields, default)]
    struct RawDemo {
        rate_hz: f64,
        count: u32,
    }

    impl Default for RawDemo {
        fn default() -> Self {
            Self {
                rate_hz: 50.0,
                count: 3,
            }
        }
    }

    impl Validate for RawDemo {
        type Valid = (f64, u32);
        fn validate(self) -> Result<Self::Valid, InvalidValue> {
            Ok((
                check_range("rate_hz", self.rate_hz, 1.0..=1000.0)?,
                check_range("count", self.count, 1..=10)?,
            ))
        }
    }

    #[test]
    fn missing_keys_take_defaults() {
        assert_eq!(load_str::<RawDemo>("", "demo.toml").unwrap(), (50.0, 3));
        assert_eq!(
            load_str::<RawDemo>("count = 7", "demo.toml").unwrap(),
            (50.0, 7)
        );
    }

    #[test]
    fn out_of_range_names_file_key_and_range() {
        let err = load_str::<RawDemo>("rate_hz = 0.5", "demo.toml").unwrap_err();
        let text = err.to_string();
        assert!(text.contains("demo.toml"), "{text}");
        assert!(text.contains("rate_hz"), "{text}");
        assert!(text.contains("1 ..= 1000"), "{text}");
    }

    #[test]
    fn nan_is_rejected() {
        let err = load_str::<RawDemo>("rate_hz = nan", "demo.toml").unwrap_err();
        assert!(matches!(err, ConfigError::Invalid { .. }), "{err}");
    }

    #[test]
    fn unknown_key_is_a_parse_error_naming_it() {
        let err = load_str::<RawDemo>("rate_hz = 5.0\nrtae = 3", "demo.toml").unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, ConfigError::Parse { .. }));
        assert!(text.contains("rtae"), "{text}");
    }

    #[test]
    fn nested_keys_are_prefixed() {
        let err = InvalidValue::new("seed", -1, "0 ..= 10").within("radio");
        assert_eq!(err.key, "radio.seed");
    }

    #[test]
    fn socket_addresses_parse_or_name_the_key() {
        assert_eq!(socket_addr("bind", "127.0.0.1:9").unwrap().port(), 9);
        let err = socket_addr("network.bind", "localhost").unwrap_err();
        assert_eq!(err.key, "network.bind");
    }

    #[test]
    fn missing_file_is_a_read_error() {
        let err = load_file::<RawDemo>(Path::new("/nonexistent/demo.toml")).unwrap_err();
        assert!(matches!(err, ConfigError::Read { .. }));
        assert!(err.to_string().contains("/nonexistent/demo.toml"));
    }
}
