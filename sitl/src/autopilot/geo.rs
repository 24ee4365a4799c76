//! Local NED metres to WGS-84 latitude/longitude around a home point, the azimuthal equidistant
//! projection PX4 uses for its local frame (`map_projection_reproject`), on a sphere of radius
//! 6371 km. Accurate to centimetres over the few hundred metres a search area spans.

/// Mean Earth radius PX4 uses, m.
const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// The origin of the local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Home {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_amsl_m: f64,
}

impl Home {
    /// Latitude and longitude (degrees) of the point `north_m`, `east_m` from home.
    pub fn reproject(&self, north_m: f64, east_m: f64) -> (f64, f64) {
        let (lat0, lon0) = (self.lat_deg.to_radians(), self.lon_deg.to_radians());
        let (x, y) = (north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M);
        let c = x.hypot(y);
        if c == 0.0 {
            return (self.lat_deg, self.lon_deg);
        }
        let (sin_c, cos_c) = c.sin_cos();
        let (sin_lat0, cos_lat0) = lat0.sin_cos();
        let lat = (cos_c * sin_lat0 + x * sin_c * cos_lat0 / c).asin();
        let lon = lon0 + (y * sin_c).atan2(c * cos_lat0 * cos_c - x * sin_lat0 * sin_c);
        (lat.to_degrees(), lon.to_degrees())
    }

    /// Altitude above mean sea level of a point `down_m` below home, m.
    pub fn amsl(&self, down_m: f64) -> f64 {
        self.alt_amsl_m - down_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_offsets_match_the_flat_earth_approximation() {
        let home = Home {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_amsl_m: 488.0,
        };
        assert_eq!(home.reproject(0.0, 0.0), (home.lat_deg, home.lon_deg));
        let (lat, lon) = home.reproject(100.0, 50.0);
        let dlat_m = (lat - home.lat_deg).to_radians() * EARTH_RADIUS_M;
        let dlon_m =
            (lon - home.lon_deg).to_radians() * EARTH_RADIUS_M * home.lat_deg.to_radians().cos();
        assert!((dlat_m - 100.0).abs() < 0.01, "{dlat_m}");
        assert!((dlon_m - 50.0).abs() < 0.01, "{dlon_m}");
        assert_eq!(home.amsl(-10.0), 498.0);
    }
}
