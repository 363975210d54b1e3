//! Occupancy grids out to the raster formats their users open: GeoTIFF (QGIS, ArcGIS) through
//! GDAL, PGM + YAML for ROS `map_server`, a PNG preview, and `foxglove.Grid` for Foxglove.

use crate::error::{Error, Result};
use crate::io::path::{Temporary, write_file_atomic};
use crate::model::grid::{CellSize, FLOAT32, Grid, GridField, GridPose, Occupancy, Thresholds};
use crate::model::{GridMessage, scan::WireQuat, scan::WireVec3};
use gdal::raster::{Buffer, GdalType};
use gdal::spatial_ref::SpatialRef;
use gdal::{Dataset, DriverManager};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// What a GeoTIFF's cells hold.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Values {
    /// Occupancy probability, Float32, NaN where unknown.
    Probability,
    /// Log-odds, Float32, NaN where unknown.
    Logodds,
    /// Byte: 0 free, 100 occupied, 255 unknown (nodata), as a ROS OccupancyGrid.
    Trinary,
}

/// Trinary byte of a cell.
const TRINARY_FREE: u8 = 0;
const TRINARY_OCCUPIED: u8 = 100;
const TRINARY_UNKNOWN: u8 = 255;

/// Grey levels of map_saver's trinary images: black occupied, white free, grey unknown.
const PGM_OCCUPIED: u8 = 0;
const PGM_FREE: u8 = 254;
const PGM_UNKNOWN: u8 = 205;

fn gdal_error(path: &Path, e: gdal::errors::GdalError) -> Error {
    Error::file(path.display().to_string(), format!("GDAL: {e}"))
}

/// The grid's cells north row first (image order), mapped by `f(cell index)`.
fn image_rows<T>(grid: &Grid, f: impl Fn(usize) -> T) -> Vec<T> {
    (0..grid.height)
        .rev()
        .flat_map(|row| (0..grid.width).map(move |col| row * grid.width + col))
        .map(f)
        .collect()
}

fn trinary_pixel(grid: &Grid, t: Thresholds, i: usize, levels: [u8; 3]) -> u8 {
    match grid.classify(i, t.occupied, t.free) {
        Occupancy::Free => levels[0],
        Occupancy::Occupied => levels[1],
        Occupancy::Unknown => levels[2],
    }
}

/// WKT of a CRS definition (`EPSG:32633`, a PROJ string, WKT).
///
/// # Errors
/// When GDAL does not know the CRS.
pub fn crs_wkt(crs: &str) -> Result<String> {
    SpatialRef::from_definition(crs)
        .and_then(|s| s.to_wkt())
        .map_err(|e| Error::crs(crs, format!("GDAL cannot use it: {e}")))
}

/// GDAL's affine geotransform of the grid: north-up, origin at the north-west corner.
pub fn geo_transform(grid: &Grid) -> [f64; 6] {
    let r = grid.resolution;
    [
        grid.origin[0],
        r,
        0.0,
        grid.origin[1] + grid.height as f64 * r,
        0.0,
        -r,
    ]
}

/// Writes a GeoTIFF, georeferenced in `crs` (none for a local frame), unknown cells nodata.
///
/// # Errors
/// When GDAL cannot write the file or does not know the CRS; nothing is left at `path` then.
pub fn write_geotiff(
    path: &Path,
    grid: &Grid,
    values: Values,
    thresholds: Thresholds,
    crs: Option<&str>,
) -> Result<()> {
    let tmp = Temporary::beside(path, None);
    let result = match values {
        Values::Probability => write_tiff_band(tmp.path(), grid, crs, f64::NAN, |i| {
            grid.probability(i).map_or(f32::NAN, |p| p as f32)
        }),
        Values::Logodds => write_tiff_band(tmp.path(), grid, crs, f64::NAN, |i| grid.log_odds[i]),
        Values::Trinary => {
            write_tiff_band(tmp.path(), grid, crs, f64::from(TRINARY_UNKNOWN), |i| {
                trinary_pixel(
                    grid,
                    thresholds,
                    i,
                    [TRINARY_FREE, TRINARY_OCCUPIED, TRINARY_UNKNOWN],
                )
            })
        }
    };
    result?;
    tmp.commit(path)
}

fn write_tiff_band<T: GdalType + Copy>(
    path: &Path,
    grid: &Grid,
    crs: Option<&str>,
    nodata: f64,
    cell: impl Fn(usize) -> T,
) -> Result<()> {
    let err = |e| gdal_error(path, e);
    let driver = DriverManager::get_driver_by_name("GTiff").map_err(err)?;
    let options = gdal::raster::RasterCreationOptions::from_iter(["COMPRESS=DEFLATE"]);
    let mut ds: Dataset = driver
        .create_with_band_type_with_options::<T, _>(path, grid.width, grid.height, 1, &options)
        .map_err(err)?;
    ds.set_geo_transform(&geo_transform(grid)).map_err(err)?;
    if let Some(crs) = crs {
        ds.set_projection(&crs_wkt(crs)?).map_err(err)?;
    }
    {
        let mut band = ds.rasterband(1).map_err(err)?;
        band.set_no_data_value(Some(nodata)).map_err(err)?;
        let mut buffer = Buffer::new((grid.width, grid.height), image_rows(grid, cell));
        band.write((0, 0), (grid.width, grid.height), &mut buffer)
            .map_err(err)?;
    }
    ds.close().map_err(err)
}

/// The PGM image beside a map_server YAML.
pub fn ros_map_image(yaml: &Path) -> std::path::PathBuf {
    yaml.with_extension("pgm")
}

/// The map_server YAML and its PGM image: `yaml` names the YAML, the image goes beside it
/// with the same stem.
///
/// # Errors
/// When a file cannot be written.
pub fn write_ros_map(yaml: &Path, grid: &Grid, thresholds: Thresholds) -> Result<()> {
    let pgm = ros_map_image(yaml);
    let image_name = pgm
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut bytes = format!("P5\n{} {}\n255\n", grid.width, grid.height).into_bytes();
    bytes.extend(image_rows(grid, |i| {
        trinary_pixel(grid, thresholds, i, [PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN])
    }));
    write_file_atomic(&pgm, &bytes)?;
    write_file_atomic(yaml, ros_yaml(&image_name, grid).as_bytes())
}

/// map_server's YAML. Its thresholds read our grey levels back: white (0.004) free, black
/// (1.0) occupied, grey 205 (0.196) between them, so unknown in ROS 1 and Nav2 alike.
pub fn ros_yaml(image: &str, grid: &Grid) -> String {
    format!(
        "image: {image}\nmode: trinary\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\n\
         occupied_thresh: 0.65\nfree_thresh: 0.1\n",
        grid.resolution, grid.origin[0], grid.origin[1]
    )
}

/// A greyscale PNG preview, as the PGM (GDAL's PNG driver).
///
/// # Errors
/// When GDAL cannot write the file.
pub fn write_png(path: &Path, grid: &Grid, thresholds: Thresholds) -> Result<()> {
    let pixels = image_rows(grid, |i| {
        trinary_pixel(grid, thresholds, i, [PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN])
    });
    write_png_bands(path, (grid.width, grid.height), &[pixels])
}

/// A colour picture of the grid (north up): `colour[i]` is cell i's RGB, row-major from row 0.
///
/// # Errors
/// When GDAL cannot write the file; nothing is left at `path` then.
pub fn write_rgb_png(path: &Path, grid: &Grid, colour: &[[u8; 3]]) -> Result<()> {
    let bands: Vec<Vec<u8>> = (0..3).map(|k| image_rows(grid, |i| colour[i][k])).collect();
    write_png_bands(path, (grid.width, grid.height), &bands)
}

/// A picture as a PNG: `rgb` is its pixels row by row from the top, three bytes each.
///
/// # Errors
/// When GDAL cannot write the file; nothing is left at `path` then.
pub fn write_rgb_image(path: &Path, (width, height): (usize, usize), rgb: &[u8]) -> Result<()> {
    let bands: Vec<Vec<u8>> = (0..3)
        .map(|k| rgb.iter().skip(k).step_by(3).copied().collect())
        .collect();
    write_png_bands(path, (width, height), &bands)
}

/// A PNG of one (grey) or three (RGB) bands in image order, written atomically.
fn write_png_bands(path: &Path, (width, height): (usize, usize), bands: &[Vec<u8>]) -> Result<()> {
    let tmp = Temporary::beside(path, None);
    let err = |e| gdal_error(path, e);
    let mem = DriverManager::get_driver_by_name("MEM").map_err(err)?;
    let ds = mem
        .create_with_band_type::<u8, _>("", width, height, bands.len())
        .map_err(err)?;
    for (k, pixels) in bands.iter().enumerate() {
        ds.rasterband(k + 1)
            .and_then(|mut band| {
                band.write(
                    (0, 0),
                    (width, height),
                    &mut Buffer::new((width, height), pixels.clone()),
                )
            })
            .map_err(err)?;
    }
    let png = DriverManager::get_driver_by_name("PNG").map_err(err)?;
    ds.create_copy(&png, tmp.path(), &Default::default())
        .and_then(|d| d.close())
        .map_err(err)?;
    tmp.commit(path)
}

/// The grid as a `foxglove.Grid`: one FLOAT32 `probability` field, NaN where unknown.
pub fn grid_message(grid: &Grid, frame_id: &str, stamp_ns: u64) -> GridMessage {
    let data: Vec<u8> = (0..grid.log_odds.len())
        .flat_map(|i| {
            grid.probability(i)
                .map_or(f32::NAN, |p| p as f32)
                .to_le_bytes()
        })
        .collect();
    GridMessage {
        timestamp: stamp_ns,
        frame_id: frame_id.to_string(),
        pose: GridPose {
            position: WireVec3 {
                x: grid.origin[0],
                y: grid.origin[1],
                z: 0.0,
            },
            orientation: WireQuat::yaw(0.0),
        },
        column_count: grid.width as u32,
        cell_size: CellSize {
            x: grid.resolution,
            y: grid.resolution,
        },
        row_stride: (grid.width * 4) as u32,
        cell_stride: 4,
        fields: vec![GridField {
            name: "probability".into(),
            offset: 0,
            numeric_type: FLOAT32,
        }],
        data,
    }
}
