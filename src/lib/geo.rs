//! Coordinate reference systems through PROJ: projected (x, y) ↔ geographic (lat, lon).

use crate::error::{Error, Result};
use proj::Proj;

/// A projected CRS with its transforms to and from WGS 84 longitude/latitude.
pub struct Projection {
    /// As given: `EPSG:32633`, a PROJ string, …
    pub crs: String,
    forward: Proj,
    inverse: Proj,
}

/// The engineering CRS of a survey not georeferenced: metres in the frame of its datum
/// station's scan, axes of no geographic direction. GDAL and QGIS read it from a GeoJSON
/// `crs` member and a GeoPackage, so a local plan never passes for WGS 84.
pub const LOCAL_FRAME_WKT: &str = "LOCAL_CS[\"stopgo local frame\",\
    LOCAL_DATUM[\"the datum station's scan\",0],UNIT[\"metre\",1],\
    AXIS[\"x\",OTHER],AXIS[\"y\",OTHER]]";

/// Whether a CRS definition is an engineering (local) one, not a projected CRS.
pub fn is_engineering(definition: &str) -> bool {
    let d = definition.trim_start();
    ["LOCAL_CS[", "ENGCRS[", "ENGINEERINGCRS["]
        .iter()
        .any(|k| d.starts_with(k))
}

/// The geographic CRS fixes are given in.
const WGS84: &str = "EPSG:4326";

/// A CRS as a reader of a report wants it: PROJ's name, the code given and the datum
/// (`WGS 84 / UTM zone 33N (EPSG:32633), datum WGS_1984`); `None` when GDAL cannot read it.
pub fn describe(crs: &str) -> Option<String> {
    let srs = gdal::spatial_ref::SpatialRef::from_definition(crs).ok()?;
    let name = srs.name().unwrap_or_else(|| crs.to_string());
    let datum = srs.get_attr_value("DATUM", 0).ok().flatten();
    Some(match datum {
        Some(d) => format!("{name} ({crs}), datum {d}"),
        None => format!("{name} ({crs})"),
    })
}

impl Projection {
    /// Builds the transforms for `crs`.
    ///
    /// # Errors
    /// When PROJ does not know the CRS, or it is not projected: a plan's coordinates are
    /// metres on a plane, and in degrees every length would be off by 10⁵.
    pub fn new(crs: &str) -> Result<Self> {
        if let Ok(srs) = gdal::spatial_ref::SpatialRef::from_definition(crs)
            && !srs.is_projected()
        {
            return Err(Error::crs(
                crs,
                "not a projected CRS (its coordinates are not metres on a plane); give a \
                 projected one, such as the UTM zone (`--crs auto`)",
            ));
        }
        let make = |from: &str, to: &str| {
            Proj::new_known_crs(from, to, None)
                .map_err(|e| Error::crs(crs, format!("PROJ cannot use it: {e}")))
        };
        Ok(Projection {
            crs: crs.to_string(),
            forward: make(WGS84, crs)?,
            inverse: make(crs, WGS84)?,
        })
    }

    /// Latitude and longitude (degrees) of a projected point.
    pub fn to_geographic(&self, x: f64, y: f64) -> Result<(f64, f64)> {
        let (lon, lat) = self
            .inverse
            .convert((x, y))
            .map_err(|e| Error::crs(&self.crs, format!("cannot unproject ({x}, {y}): {e}")))?;
        Ok((lat, lon))
    }

    /// Projected coordinates of a latitude/longitude (degrees).
    pub fn to_projected(&self, lat: f64, lon: f64) -> Result<(f64, f64)> {
        self.forward
            .convert((lon, lat))
            .map_err(|e| Error::crs(&self.crs, format!("cannot project ({lat}, {lon}): {e}")))
    }

    /// Point scale factor k and meridian convergence γ (rad, grid north from true north,
    /// positive east) at a projected point, by finite differences of the projection: a
    /// ground distance d becomes k·d on the grid, a true azimuth A becomes A − γ.
    pub fn factors(&self, x: f64, y: f64) -> Result<(f64, f64)> {
        let (lat, lon) = self.to_geographic(x, y)?;
        // 1e-6 deg ≈ 0.1 m: small enough for the factors to 1e-9, large enough for rounding.
        let h = 1e-6;
        let (xn, yn) = self.to_projected(lat + h, lon)?;
        let (xe, ye) = self.to_projected(lat, lon + h)?;
        let a = 6_378_137.0_f64;
        let f = 1.0 / 298.257_223_563;
        let e2 = f * (2.0 - f);
        let phi = lat.to_radians();
        let w = (1.0 - e2 * phi.sin().powi(2)).sqrt();
        let meridian_radius = a * (1.0 - e2) / w.powi(3);
        let normal_radius = a / w;
        let ground_north = meridian_radius * h.to_radians();
        let ground_east = normal_radius * phi.cos() * h.to_radians();
        let k_north = (xn - x).hypot(yn - y) / ground_north;
        let k_east = (xe - x).hypot(ye - y) / ground_east;
        // A conformal projection has one scale in every direction; average the two.
        let k = 0.5 * (k_north + k_east);
        let gamma = (xn - x).atan2(yn - y);
        Ok((k, -gamma))
    }
}
