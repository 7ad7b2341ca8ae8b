//! ROS map_server maps: a PGM image and a YAML description, written and read back.
//!
//! The YAML has the keys `image`, `resolution`, `origin`, `negate: 0`, `occupied_thresh:
//! 0.65`, `free_thresh: 0.196` and `mode: trinary`. The PGM is binary (`P5`), 8 bits: 254 for
//! free cells, 0 for occupied cells, 205 for unknown ones. The image's first row is the map's
//! top (largest y); `origin` is the world pose of the lower-left corner of the lower-left
//! pixel. map_server reads a pixel `v` as probability `(255 − v)/255` (with `negate: 0`) and
//! compares it with the thresholds, which gives back the same three states.

use std::fmt::Write as _;
use std::path::Path;

use super::grid::{CellState, FREE_THRESHOLD, OCCUPIED_THRESHOLD, OccupancyGrid};

/// Pixel value of a free cell.
pub const FREE_PIXEL: u8 = 254;
/// Pixel value of an occupied cell.
pub const OCCUPIED_PIXEL: u8 = 0;
/// Pixel value of an unknown cell.
pub const UNKNOWN_PIXEL: u8 = 205;

/// A map image and its description.
#[derive(Debug, Clone, PartialEq)]
pub struct MapImage {
    /// The image file's name, relative to the YAML file.
    pub image: String,
    /// Cell size, metres per pixel.
    pub resolution_m: f64,
    /// World pose `[x, y, yaw]` of the lower-left pixel's lower-left corner.
    pub origin: [f64; 3],
    /// `negate` (0: white is free).
    pub negate: bool,
    /// `occupied_thresh`.
    pub occupied_thresh: f64,
    /// `free_thresh`.
    pub free_thresh: f64,
    /// `mode` (`trinary` when written here).
    pub mode: String,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Pixel values, row by row from the top.
    pub pixels: Vec<u8>,
}

/// Errors reading or writing a map.
#[derive(Debug, thiserror::Error)]
pub enum MapFileError {
    /// A file cannot be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The YAML description is malformed.
    #[error("{path}, line {line}: {message}")]
    Yaml {
        /// The file.
        path: String,
        /// Line, 1-based.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The PGM image is malformed.
    #[error("{path}: {message}")]
    Pgm {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

impl MapImage {
    /// The trinary image of a grid, cropped to the observed cells (plus one cell around them);
    /// an empty grid gives a 1 × 1 unknown image at the world origin.
    #[must_use]
    pub fn from_grid(grid: &OccupancyGrid, image: &str) -> Self {
        let mut low = (i64::MAX, i64::MAX);
        let mut high = (i64::MIN, i64::MIN);
        for (cell, l) in grid.cells() {
            if l != 0.0 {
                low = (low.0.min(cell.0), low.1.min(cell.1));
                high = (high.0.max(cell.0), high.1.max(cell.1));
            }
        }
        if low.0 > high.0 {
            low = (0, 0);
            high = (0, 0);
        } else {
            low = (low.0 - 1, low.1 - 1);
            high = (high.0 + 1, high.1 + 1);
        }
        let width = usize::try_from(high.0 - low.0 + 1).unwrap_or(1);
        let height = usize::try_from(high.1 - low.1 + 1).unwrap_or(1);
        let mut pixels = Vec::with_capacity(width * height);
        for row in 0..height {
            let j = high.1 - row as i64;
            for column in 0..width {
                let i = low.0 + column as i64;
                pixels.push(match grid.state((i, j)) {
                    CellState::Free => FREE_PIXEL,
                    CellState::Occupied => OCCUPIED_PIXEL,
                    CellState::Unknown => UNKNOWN_PIXEL,
                });
            }
        }
        let c = grid.cell_m();
        Self {
            image: image.to_string(),
            resolution_m: c,
            origin: [low.0 as f64 * c, low.1 as f64 * c, 0.0],
            negate: false,
            occupied_thresh: OCCUPIED_THRESHOLD,
            free_thresh: FREE_THRESHOLD,
            mode: "trinary".into(),
            width,
            height,
            pixels,
        }
    }

    /// The state map_server gives a pixel value under this description's thresholds.
    #[must_use]
    pub fn state_of_pixel(&self, value: u8) -> CellState {
        let mut p = f64::from(255 - value) / 255.0;
        if self.negate {
            p = 1.0 - p;
        }
        if p > self.occupied_thresh {
            CellState::Occupied
        } else if p < self.free_thresh {
            CellState::Free
        } else {
            CellState::Unknown
        }
    }

    /// Every pixel as a world-lattice cell (cell size = resolution, lattice at the world
    /// origin) and its state. Assumes `origin` lies on the lattice (as written here) and yaw
    /// 0; other origins are rounded to the nearest lattice point.
    pub fn cells(&self) -> impl Iterator<Item = ((i64, i64), CellState)> + '_ {
        let low_i = (self.origin[0] / self.resolution_m).round() as i64;
        let low_j = (self.origin[1] / self.resolution_m).round() as i64;
        let top_j = low_j + self.height as i64 - 1;
        self.pixels.iter().enumerate().map(move |(k, &v)| {
            let (column, row) = (k % self.width.max(1), k / self.width.max(1));
            ((low_i + column as i64, top_j - row as i64), self.state_of_pixel(v))
        })
    }

    /// The YAML text.
    #[must_use]
    pub fn yaml(&self) -> String {
        let mut text = String::new();
        let _ = writeln!(text, "image: {}", self.image);
        let _ = writeln!(text, "resolution: {}", self.resolution_m);
        let _ =
            writeln!(text, "origin: [{}, {}, {}]", self.origin[0], self.origin[1], self.origin[2]);
        let _ = writeln!(text, "negate: {}", u8::from(self.negate));
        let _ = writeln!(text, "occupied_thresh: {}", self.occupied_thresh);
        let _ = writeln!(text, "free_thresh: {}", self.free_thresh);
        let _ = writeln!(text, "mode: {}", self.mode);
        text
    }

    /// The binary PGM bytes.
    #[must_use]
    pub fn pgm(&self) -> Vec<u8> {
        let mut bytes = format!("P5\n{} {}\n255\n", self.width, self.height).into_bytes();
        bytes.extend_from_slice(&self.pixels);
        bytes
    }

    /// Writes `DIR/STEM.pgm` and `DIR/STEM.yaml` (the description names `STEM.pgm`).
    ///
    /// # Errors
    ///
    /// [`MapFileError::Io`] if a file cannot be written.
    pub fn write(&self, dir: &Path, stem: &str) -> Result<(), MapFileError> {
        let mut described = self.clone();
        described.image = format!("{stem}.pgm");
        let write = |name: String, bytes: &[u8]| {
            let path = dir.join(name);
            std::fs::write(&path, bytes)
                .map_err(|source| MapFileError::Io { path: path.display().to_string(), source })
        };
        write(format!("{stem}.pgm"), &described.pgm())?;
        write(format!("{stem}.yaml"), described.yaml().as_bytes())
    }

    /// Reads a YAML description and the image it names (relative to the YAML's folder).
    ///
    /// # Errors
    ///
    /// [`MapFileError`] naming the file, and the line for the YAML.
    pub fn read(yaml_path: &Path) -> Result<Self, MapFileError> {
        let name = yaml_path.display().to_string();
        let text = std::fs::read_to_string(yaml_path)
            .map_err(|source| MapFileError::Io { path: name.clone(), source })?;
        let mut map = Self::parse_yaml(&text).map_err(|(line, message)| MapFileError::Yaml {
            path: name.clone(),
            line,
            message,
        })?;
        let image_path = yaml_path.parent().unwrap_or(Path::new(".")).join(&map.image);
        let image_name = image_path.display().to_string();
        let bytes = std::fs::read(&image_path)
            .map_err(|source| MapFileError::Io { path: image_name.clone(), source })?;
        let (width, height, pixels) =
            parse_pgm(&bytes).map_err(|message| MapFileError::Pgm { path: image_name, message })?;
        map.width = width;
        map.height = height;
        map.pixels = pixels;
        Ok(map)
    }

    /// Parses the description (the image fields stay empty). Errors give the line.
    fn parse_yaml(text: &str) -> Result<Self, (usize, String)> {
        let mut map = Self {
            image: String::new(),
            resolution_m: 0.0,
            origin: [0.0; 3],
            negate: false,
            occupied_thresh: OCCUPIED_THRESHOLD,
            free_thresh: FREE_THRESHOLD,
            mode: "trinary".into(),
            width: 0,
            height: 0,
            pixels: Vec::new(),
        };
        let (mut has_image, mut has_resolution, mut has_origin) = (false, false, false);
        for (index, raw) in text.lines().enumerate() {
            let line = index + 1;
            let content = raw.split('#').next().unwrap_or("").trim();
            if content.is_empty() {
                continue;
            }
            let (key, value) = content
                .split_once(':')
                .ok_or_else(|| (line, format!("expected `key: value`, found {content:?}")))?;
            let value = value.trim();
            let number = |v: &str| {
                v.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| (line, format!("{} is not a number: {v:?}", key.trim())))
            };
            match key.trim() {
                "image" => {
                    map.image = value.trim_matches(['"', '\'']).to_string();
                    has_image = !map.image.is_empty();
                }
                "resolution" => {
                    map.resolution_m = number(value)?;
                    if map.resolution_m <= 0.0 {
                        return Err((line, "resolution must be positive".into()));
                    }
                    has_resolution = true;
                }
                "origin" => {
                    let inner = value
                        .strip_prefix('[')
                        .and_then(|v| v.strip_suffix(']'))
                        .ok_or_else(|| (line, "origin must be [x, y, yaw]".to_string()))?;
                    let parts: Vec<&str> = inner.split(',').collect();
                    if parts.len() != 3 {
                        return Err((line, "origin must have three numbers".into()));
                    }
                    for (slot, part) in map.origin.iter_mut().zip(parts) {
                        *slot = number(part)?;
                    }
                    has_origin = true;
                }
                "negate" => {
                    map.negate = match value {
                        "0" => false,
                        "1" => true,
                        other => return Err((line, format!("negate must be 0 or 1: {other:?}"))),
                    }
                }
                "occupied_thresh" => map.occupied_thresh = number(value)?,
                "free_thresh" => map.free_thresh = number(value)?,
                "mode" => map.mode = value.to_string(),
                other => return Err((line, format!("unknown key {other:?}"))),
            }
        }
        let last = text.lines().count().max(1);
        for (present, key) in
            [(has_image, "image"), (has_resolution, "resolution"), (has_origin, "origin")]
        {
            if !present {
                return Err((last, format!("missing key `{key}`")));
            }
        }
        Ok(map)
    }
}

/// Parses a binary 8-bit PGM (`P5`, comments allowed in the header): width, height, pixels.
fn parse_pgm(bytes: &[u8]) -> Result<(usize, usize, Vec<u8>), String> {
    let mut position = 0;
    let mut token = || -> Result<String, String> {
        loop {
            while position < bytes.len() && bytes[position].is_ascii_whitespace() {
                position += 1;
            }
            if position < bytes.len() && bytes[position] == b'#' {
                while position < bytes.len() && bytes[position] != b'\n' {
                    position += 1;
                }
                continue;
            }
            break;
        }
        let start = position;
        while position < bytes.len() && !bytes[position].is_ascii_whitespace() {
            position += 1;
        }
        if start == position {
            return Err("header ends early".into());
        }
        Ok(String::from_utf8_lossy(&bytes[start..position]).into_owned())
    };
    if token()? != "P5" {
        return Err("not a binary PGM (P5)".into());
    }
    let mut number = |what: &str| -> Result<usize, String> {
        let t = token()?;
        t.parse::<usize>().map_err(|_| format!("bad {what} {t:?}"))
    };
    let width = number("width")?;
    let height = number("height")?;
    let max = number("maximum value")?;
    if max != 255 {
        return Err(format!("maximum value {max}: only 8-bit images (255) are read"));
    }
    // Exactly one whitespace byte follows the maximum value.
    let data_start = position + 1;
    let size = width.checked_mul(height).ok_or("image too large")?;
    let data = bytes
        .get(data_start..)
        .filter(|d| d.len() >= size)
        .ok_or_else(|| format!("{size} pixels expected, the file has fewer"))?;
    Ok((width, height, data[..size].to_vec()))
}
