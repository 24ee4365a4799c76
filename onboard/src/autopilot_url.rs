//! Where the autopilot is: a MAVLink connection URL (`udpout:`, `udpin:`, `serial:`), parsed once.

use std::net::SocketAddr;

/// PX4 SITL's API/offboard link of instance 0 binds this port; instance i binds `+ i`.
pub const PX4_SITL_API_PORT: u16 = 14580;

/// Serial baud rates accepted (inclusive).
pub const BAUD_RANGE: std::ops::RangeInclusive<u32> = 1200..=4_000_000;

/// A parsed autopilot URL.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AutopilotUrl {
    /// Send first to this address (the PX4 SITL convention for companion computers).
    UdpOut(SocketAddr),
    /// Listen on this address.
    UdpIn(SocketAddr),
    /// A serial device.
    Serial {
        /// Device path, e.g. `/dev/ttyACM0`.
        device: String,
        /// Baud rate.
        baud: u32,
    },
}

impl AutopilotUrl {
    /// The PX4 SITL API link of vehicle `index` (0-based): `udpout:127.0.0.1:<14580 + index>`.
    pub fn px4_sitl(index: u16) -> Self {
        Self::UdpOut(SocketAddr::from((
            [127, 0, 0, 1],
            PX4_SITL_API_PORT + index,
        )))
    }
}

impl std::str::FromStr for AutopilotUrl {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (scheme, rest) = s.split_once(':').ok_or_else(|| {
            "expected udpout:IP:PORT, udpin:IP:PORT or serial:DEVICE:BAUD".to_owned()
        })?;
        let addr = |r: &str| {
            r.parse::<SocketAddr>()
                .map_err(|_| format!("{r:?} is not IP:PORT"))
        };
        match scheme {
            "udpout" => {
                let a = addr(rest)?;
                // the link only accepts datagrams from this address, and nobody answers from
                // 0.0.0.0 (MAVSDK refuses it too)
                if a.ip().is_unspecified() || a.port() == 0 {
                    return Err(format!(
                        "udpout needs the autopilot's address, {a} is not one"
                    ));
                }
                Ok(Self::UdpOut(a))
            }
            "udpin" => Ok(Self::UdpIn(addr(rest)?)),
            "serial" => {
                let (device, baud) = rest
                    .rsplit_once(':')
                    .ok_or_else(|| "serial URL needs DEVICE:BAUD".to_owned())?;
                let baud: u32 = baud
                    .parse()
                    .map_err(|_| format!("baud {baud:?} is not a number"))?;
                if device.is_empty() {
                    return Err("serial URL has no device".to_owned());
                }
                if !BAUD_RANGE.contains(&baud) {
                    return Err(format!("baud {baud} outside 1200..=4000000"));
                }
                Ok(Self::Serial {
                    device: device.to_owned(),
                    baud,
                })
            }
            other => Err(format!(
                "unknown scheme {other:?}; use udpout, udpin or serial"
            )),
        }
    }
}

impl std::fmt::Display for AutopilotUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::UdpOut(a) => write!(f, "udpout:{a}"),
            Self::UdpIn(a) => write!(f, "udpin:{a}"),
            Self::Serial { device, baud } => write!(f, "serial:{device}:{baud}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_scheme_and_round_trips() {
        for text in [
            "udpout:127.0.0.1:14580",
            "udpin:0.0.0.0:14540",
            "serial:/dev/ttyACM0:921600",
        ] {
            let url: AutopilotUrl = text.parse().unwrap();
            assert_eq!(url.to_string(), text);
        }
        assert_eq!(
            AutopilotUrl::px4_sitl(3).to_string(),
            "udpout:127.0.0.1:14583"
        );
    }

    #[test]
    fn rejects_bad_urls() {
        for text in [
            "",
            "tcp:1.2.3.4:5",
            "udpout:localhost",
            "udpout:0.0.0.0:14580",
            "udpout:127.0.0.1:0",
            "serial:/dev/ttyS0",
            "serial::9600",
            "serial:/dev/x:12",
        ] {
            assert!(text.parse::<AutopilotUrl>().is_err(), "{text}");
        }
    }
}
