//! Virtual rooms: walls and boxes as polygons, ray casting, and the ground truth of a map.
//!
//! A [`Room`] is a set of closed polygons in a world frame that follows REP 103: x east, y
//! north, metres, yaw counter-clockwise from east. A *wall* polygon is the outline of a room:
//! its inside is free space. A *box* polygon is an obstacle: its inside is solid. Every edge
//! has a reflectance in 0–1 (the fraction of the emitter's light a surface sends back; the
//! simulator turns it into a signal level).
//!
//! The room answers three questions:
//!
//! - [`Room::cast`]: where does a ray from a point first meet a surface, and which surface?
//! - [`Room::is_free`] and [`Room::is_inside`]: may a robot stand here?
//! - [`Room::wall_cells`]: which cells of a grid of any cell size do the surfaces pass
//!   through? This is the ground truth that a map built from scans is compared with.
//!
//! Rooms are read from TOML ([`Room::from_toml_str`], [`Room::from_file`]); the format is in
//! `docs/rooms.md`. Every error in a room file names its line and column. [`Room::default`]
//! is the built-in room (also shipped as `host/data/rooms/default.toml`).
//!
//! # Polygons
//!
//! A polygon is a list of at least three vertices and is always closed: the last vertex joins
//! the first. A list whose last vertex repeats the first is accepted and the repeat dropped.
//! A shape declared `closed = false`, or with fewer than three distinct vertices, is an
//! *unclosed polygon* and an error: the free-space test needs an inside and an outside (draw
//! a thin partition as a thin box). Edges must not cross each other.

use std::collections::BTreeSet;
use std::fmt;
use std::path::Path;

use nalgebra::{Point2, Vector2};
use serde::Deserialize;
use toml::Spanned;

/// Reflectance of a white surface (matte white paper or paint).
pub const WHITE: f64 = 0.90;
/// Reflectance of a gray surface (the 18 % photographic gray card).
pub const GRAY: f64 = 0.18;

/// What a polygon's inside is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapeKind {
    /// A room outline: the inside is free space.
    Wall,
    /// An obstacle: the inside is solid.
    Box,
}

impl ShapeKind {
    /// The name used in room files (`wall`, `box`).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Wall => "wall",
            Self::Box => "box",
        }
    }
}

/// A closed polygon with a reflectance per edge.
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    /// A name for reports (`wall 1`, `box 2` when the file gives none).
    pub name: String,
    /// Wall outline or box.
    pub kind: ShapeKind,
    /// The vertices in order, metres, world frame; the last joins the first.
    pub vertices: Vec<Point2<f64>>,
    /// Reflectance of edge `i` (from vertex `i` to vertex `i + 1`), 0–1.
    pub edge_reflectance: Vec<f64>,
}

impl Shape {
    /// A shape with the same reflectance on every edge, checked like a room file's shape.
    ///
    /// # Errors
    ///
    /// [`ShapeError`] for fewer than three vertices, a non-finite coordinate, a reflectance
    /// outside 0–1 or crossing edges.
    pub fn new(
        name: impl Into<String>,
        kind: ShapeKind,
        vertices: Vec<Point2<f64>>,
        reflectance: f64,
    ) -> Result<Self, ShapeError> {
        let vertices = close_vertices(vertices);
        let shape = Self {
            name: name.into(),
            kind,
            edge_reflectance: vec![reflectance; vertices.len()],
            vertices,
        };
        shape.check()?;
        Ok(shape)
    }

    /// An axis-aligned or rotated rectangle of `size_m` (width along the rotated x axis,
    /// height along the rotated y axis) around `center`, rotated by `yaw_rad`.
    ///
    /// # Errors
    ///
    /// [`ShapeError::NonPositiveSize`] for a size that is not positive, and the errors of
    /// [`Shape::new`].
    pub fn rectangle(
        name: impl Into<String>,
        kind: ShapeKind,
        center: Point2<f64>,
        size_m: [f64; 2],
        yaw_rad: f64,
        reflectance: f64,
    ) -> Result<Self, ShapeError> {
        if !(size_m[0] > 0.0 && size_m[1] > 0.0 && size_m.iter().all(|s| s.is_finite())) {
            return Err(ShapeError::NonPositiveSize);
        }
        Self::new(name, kind, rectangle_vertices(center, size_m, yaw_rad), reflectance)
    }

    /// The edges as `(index, from, to)`.
    pub fn edges(&self) -> impl Iterator<Item = (usize, Point2<f64>, Point2<f64>)> + '_ {
        let n = self.vertices.len();
        (0..n).map(move |i| (i, self.vertices[i], self.vertices[(i + 1) % n]))
    }

    /// Whether `point` is strictly inside the polygon (even–odd rule; points on an edge may
    /// go either way).
    #[must_use]
    pub fn contains(&self, point: Point2<f64>) -> bool {
        let mut inside = false;
        for (_, a, b) in self.edges() {
            if (a.y > point.y) != (b.y > point.y) {
                let x_cross = a.x + (point.y - a.y) / (b.y - a.y) * (b.x - a.x);
                if point.x < x_cross {
                    inside = !inside;
                }
            }
        }
        inside
    }

    fn check(&self) -> Result<(), ShapeError> {
        if self.vertices.len() < 3 {
            return Err(ShapeError::TooFewVertices { count: self.vertices.len() });
        }
        if self.vertices.iter().any(|v| !(v.x.is_finite() && v.y.is_finite())) {
            return Err(ShapeError::NonFinite);
        }
        if self.edge_reflectance.len() != self.vertices.len() {
            return Err(ShapeError::EdgeCount {
                edges: self.vertices.len(),
                given: self.edge_reflectance.len(),
            });
        }
        if let Some(&r) = self.edge_reflectance.iter().find(|r| !(0.0..=1.0).contains(*r)) {
            return Err(ShapeError::ReflectanceOutOfRange(r));
        }
        if let Some((a, b)) = self.crossing_edges() {
            return Err(ShapeError::SelfIntersection { first: a, second: b });
        }
        Ok(())
    }

    /// The first pair of edges that cross or touch without being neighbours, or a zero-length
    /// edge paired with itself. Quadratic in the vertex count, which is small in a room.
    fn crossing_edges(&self) -> Option<(usize, usize)> {
        let n = self.vertices.len();
        let edges: Vec<_> = self.edges().collect();
        for &(i, a, b) in &edges {
            if (b - a).norm() < 1e-12 {
                return Some((i, i));
            }
            for &(j, c, d) in &edges[i + 1..] {
                let neighbours = j == i + 1 || (i == 0 && j == n - 1);
                if !neighbours && segments_touch(a, b, c, d) {
                    return Some((i, j));
                }
            }
        }
        None
    }
}

/// Corners of a rectangle, counter-clockwise.
fn rectangle_vertices(center: Point2<f64>, size_m: [f64; 2], yaw_rad: f64) -> Vec<Point2<f64>> {
    let (sin, cos) = yaw_rad.sin_cos();
    let (half_w, half_h) = (size_m[0] / 2.0, size_m[1] / 2.0);
    [(-half_w, -half_h), (half_w, -half_h), (half_w, half_h), (-half_w, half_h)]
        .iter()
        .map(|&(x, y)| Point2::new(center.x + cos * x - sin * y, center.y + sin * x + cos * y))
        .collect()
}

/// Drops a last vertex that repeats the first.
fn close_vertices(mut vertices: Vec<Point2<f64>>) -> Vec<Point2<f64>> {
    if vertices.len() > 1 && vertices.first() == vertices.last() {
        vertices.pop();
    }
    vertices
}

fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Whether segments `ab` and `cd` share a point (including touching and collinear overlap).
fn segments_touch(a: Point2<f64>, b: Point2<f64>, c: Point2<f64>, d: Point2<f64>) -> bool {
    let orientation = |p: Point2<f64>, q: Point2<f64>, r: Point2<f64>| {
        let value = cross(q - p, r - p);
        if value.abs() < 1e-12 { 0 } else { value.signum() as i8 }
    };
    let on_segment = |p: Point2<f64>, q: Point2<f64>, r: Point2<f64>| {
        r.x >= p.x.min(q.x) - 1e-12
            && r.x <= p.x.max(q.x) + 1e-12
            && r.y >= p.y.min(q.y) - 1e-12
            && r.y <= p.y.max(q.y) + 1e-12
    };
    let (o1, o2, o3, o4) = (orientation(a, b, c), orientation(a, b, d), orientation(c, d, a), {
        orientation(c, d, b)
    });
    if o1 != o2 && o3 != o4 {
        return true;
    }
    (o1 == 0 && on_segment(a, b, c))
        || (o2 == 0 && on_segment(a, b, d))
        || (o3 == 0 && on_segment(c, d, a))
        || (o4 == 0 && on_segment(c, d, b))
}

/// An edge of a room: shape index (into [`Room::shapes`]) and edge index within the shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Surface {
    /// Index of the shape in [`Room::shapes`].
    pub shape: usize,
    /// Index of the edge: from vertex `edge` to vertex `edge + 1`.
    pub edge: usize,
}

/// Where a ray meets a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance from the ray's origin, metres.
    pub range_m: f64,
    /// Reflectance of the surface, 0–1.
    pub reflectance: f64,
    /// Which edge was hit.
    pub surface: Surface,
    /// Angle between the ray and the surface's normal, radians, 0 (head-on) to π/2 (grazing).
    pub incidence_rad: f64,
    /// The point hit, world frame.
    pub point: Point2<f64>,
}

/// A checked room: at least one shape, every shape a closed polygon.
#[derive(Debug, Clone, PartialEq)]
pub struct Room {
    name: String,
    shapes: Vec<Shape>,
}

impl Default for Room {
    /// The built-in room: 3 m × 2.5 m, white and gray walls, three boxes. From most free
    /// points a 20–150 cm ranger sees two or three walls and a box. The same room is in
    /// `host/data/rooms/default.toml`.
    fn default() -> Self {
        let p = Point2::new;
        let outline = Shape {
            name: "outline".into(),
            kind: ShapeKind::Wall,
            vertices: vec![p(0.0, 0.0), p(3.0, 0.0), p(3.0, 2.5), p(0.0, 2.5)],
            // South and north white, east and west gray.
            edge_reflectance: vec![WHITE, GRAY, WHITE, GRAY],
        };
        let rectangle = |name: &str, center, size: [f64; 2], yaw_deg: f64, reflectance| Shape {
            name: name.into(),
            kind: ShapeKind::Box,
            vertices: rectangle_vertices(center, size, yaw_deg.to_radians()),
            edge_reflectance: vec![reflectance; 4],
        };
        let shapes = vec![
            outline,
            rectangle("crate", p(0.75, 1.85), [0.40, 0.30], 0.0, GRAY),
            rectangle("bin", p(2.2, 0.7), [0.30, 0.30], 30.0, WHITE),
            Shape {
                name: "wedge".into(),
                kind: ShapeKind::Box,
                vertices: vec![p(2.55, 2.5), p(3.0, 2.05), p(3.0, 2.5)],
                edge_reflectance: vec![WHITE, GRAY, WHITE],
            },
        ];
        Self { name: "default".into(), shapes }
    }
}

impl Room {
    /// A room from shapes, each checked.
    ///
    /// # Errors
    ///
    /// [`ShapeError::NoShapes`] for an empty list, or the first shape's error with its index.
    pub fn new(name: impl Into<String>, shapes: Vec<Shape>) -> Result<Self, (usize, ShapeError)> {
        if shapes.is_empty() {
            return Err((0, ShapeError::NoShapes));
        }
        for (index, shape) in shapes.iter().enumerate() {
            shape.check().map_err(|e| (index, e))?;
        }
        Ok(Self { name: name.into(), shapes })
    }

    /// The room's name (`default` for the built-in room; from the file's `name` key).
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The shapes, walls and boxes in file order.
    #[must_use]
    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }

    /// Reads a room file.
    ///
    /// # Errors
    ///
    /// [`RoomFileError`]: the file cannot be read, or its text is not a valid room (with the
    /// line and column).
    pub fn from_file(path: &Path) -> Result<Self, RoomFileError> {
        let text = std::fs::read_to_string(path).map_err(|e| RoomFileError {
            line: 0,
            column: 0,
            kind: RoomErrorKind::Io(format!("{}: {e}", path.display())),
        })?;
        Self::from_toml_str(&text)
    }

    /// Parses a room from TOML text (the format of `docs/rooms.md`).
    ///
    /// # Errors
    ///
    /// [`RoomFileError`] with the line and column (1-based) of the offending key or value.
    pub fn from_toml_str(text: &str) -> Result<Self, RoomFileError> {
        let located = |offset: usize, kind| {
            let (line, column) = line_column(text, offset);
            RoomFileError { line, column, kind }
        };
        let raw: RawRoom = toml::from_str(text).map_err(|e| {
            let offset = e.span().map_or(0, |s| s.start);
            located(offset, RoomErrorKind::Syntax(e.message().to_string()))
        })?;
        let mut shapes = Vec::new();
        for (kind, list) in [(ShapeKind::Wall, raw.wall), (ShapeKind::Box, raw.boxes)] {
            for (index, raw_shape) in list.into_iter().enumerate() {
                let header = raw_shape.span().start;
                let default_name = format!("{} {}", kind.name(), index + 1);
                let shape = raw_shape
                    .into_inner()
                    .into_shape(kind, default_name)
                    .map_err(|(offset, e)| located(offset.unwrap_or(header), e))?;
                shapes.push(shape);
            }
        }
        if shapes.is_empty() {
            return Err(located(0, RoomErrorKind::Shape(ShapeError::NoShapes)));
        }
        Ok(Self { name: raw.name.unwrap_or_else(|| "room".into()), shapes })
    }

    /// The smallest axis-aligned box around all shapes: `(min, max)` corners.
    #[must_use]
    pub fn bounds(&self) -> (Point2<f64>, Point2<f64>) {
        let mut min = Point2::new(f64::INFINITY, f64::INFINITY);
        let mut max = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for v in self.shapes.iter().flat_map(|s| &s.vertices) {
            min = Point2::new(min.x.min(v.x), min.y.min(v.y));
            max = Point2::new(max.x.max(v.x), max.y.max(v.y));
        }
        (min, max)
    }

    /// Whether `point` is inside a wall outline (any, if the room has several).
    #[must_use]
    pub fn is_inside(&self, point: Point2<f64>) -> bool {
        self.shapes.iter().any(|s| s.kind == ShapeKind::Wall && s.contains(point))
    }

    /// Whether `point` is free space: inside a wall outline (or anywhere, for a room of boxes
    /// only) and inside no box.
    #[must_use]
    pub fn is_free(&self, point: Point2<f64>) -> bool {
        let has_walls = self.shapes.iter().any(|s| s.kind == ShapeKind::Wall);
        (!has_walls || self.is_inside(point))
            && !self.shapes.iter().any(|s| s.kind == ShapeKind::Box && s.contains(point))
    }

    /// Whether `point` is free and at least `clearance_m` from every surface.
    #[must_use]
    pub fn is_free_with_clearance(&self, point: Point2<f64>, clearance_m: f64) -> bool {
        self.is_free(point)
            && self.surfaces().all(|(_, a, b, _)| distance_to_segment(point, a, b) >= clearance_m)
    }

    /// Every edge: surface, endpoints, reflectance.
    pub fn surfaces(&self) -> impl Iterator<Item = (Surface, Point2<f64>, Point2<f64>, f64)> + '_ {
        self.shapes.iter().enumerate().flat_map(|(shape_index, shape)| {
            shape.edges().map(move |(edge, a, b)| {
                (Surface { shape: shape_index, edge }, a, b, shape.edge_reflectance[edge])
            })
        })
    }

    /// The first surface a ray meets within `max_range_m`.
    ///
    /// The ray starts at `origin` and points at `heading_rad` (world yaw, counter-clockwise
    /// from east). A surface at range 0 (the origin on an edge) is not a hit; a ray that
    /// meets two surfaces at the same range (a corner) reports the one listed first.
    ///
    /// # Units
    ///
    /// Metres and radians.
    #[must_use]
    pub fn cast(&self, origin: Point2<f64>, heading_rad: f64, max_range_m: f64) -> Option<Hit> {
        let direction = Vector2::new(heading_rad.cos(), heading_rad.sin());
        let mut best: Option<Hit> = None;
        for (surface, a, b, reflectance) in self.surfaces() {
            let edge = b - a;
            let denominator = cross(direction, edge);
            if denominator.abs() < 1e-15 {
                continue; // parallel: a grazing ray along an edge sees nothing
            }
            let offset = a - origin;
            let t = cross(offset, edge) / denominator;
            let u = cross(offset, direction) / denominator;
            if !(1e-9..=max_range_m).contains(&t) || !(0.0..=1.0).contains(&u) {
                continue;
            }
            if best.is_some_and(|h| h.range_m <= t) {
                continue;
            }
            let normal = Vector2::new(-edge.y, edge.x).normalize();
            let incidence_rad = direction.dot(&normal).abs().clamp(0.0, 1.0).acos();
            best = Some(Hit {
                range_m: t,
                reflectance,
                surface,
                incidence_rad,
                point: origin + direction * t,
            });
        }
        best
    }

    /// The cells of a square grid that the room's surfaces pass through.
    ///
    /// Cell `(i, j)` covers `[origin.x + i·cell_m, origin.x + (i+1)·cell_m) × [origin.y +
    /// j·cell_m, origin.y + (j+1)·cell_m)`. Every edge is traversed exactly (each cell the
    /// segment passes through, a "supercover"), so a wall is one or two cells thick.
    ///
    /// # Units
    ///
    /// Metres. A `cell_m` that is not positive and finite gives an empty set.
    #[must_use]
    pub fn wall_cells(&self, cell_m: f64, origin: Point2<f64>) -> BTreeSet<(i64, i64)> {
        let mut cells = BTreeSet::new();
        if !(cell_m > 0.0 && cell_m.is_finite()) {
            return cells;
        }
        for (_, a, b, _) in self.surfaces() {
            let to_grid = |p: Point2<f64>| ((p.x - origin.x) / cell_m, (p.y - origin.y) / cell_m);
            traverse_cells(to_grid(a), to_grid(b), |cell| {
                cells.insert(cell);
            });
        }
        cells
    }
}

/// Distance from `p` to segment `ab`.
#[must_use]
pub fn distance_to_segment(p: Point2<f64>, a: Point2<f64>, b: Point2<f64>) -> f64 {
    let ab = b - a;
    let length_sq = ab.norm_squared();
    let t = if length_sq > 0.0 { ((p - a).dot(&ab) / length_sq).clamp(0.0, 1.0) } else { 0.0 };
    (p - (a + ab * t)).norm()
}

/// Visits every grid cell that the segment from `from` to `to` (in cell units) passes
/// through, in order from `from` (Amanatides & Woo 1987, "A fast voxel traversal algorithm",
/// §2 in 2-D). Non-finite input visits nothing; the walk is bounded by the segment's length.
pub fn traverse_cells(from: (f64, f64), to: (f64, f64), mut visit: impl FnMut((i64, i64))) {
    if ![from.0, from.1, to.0, to.1].iter().all(|v| v.is_finite() && v.abs() < 1e12) {
        return;
    }
    let floor = |v: f64| v.floor() as i64;
    let (mut i, mut j) = (floor(from.0), floor(from.1));
    let (end_i, end_j) = (floor(to.0), floor(to.1));
    let (dx, dy) = (to.0 - from.0, to.1 - from.1);
    let step_i: i64 = if dx > 0.0 { 1 } else { -1 };
    let step_j: i64 = if dy > 0.0 { 1 } else { -1 };
    // Parameter t in 0..1 along the segment at which the next vertical / horizontal cell
    // boundary is crossed, and the t between two boundaries.
    let boundary = |start: f64, cell: i64, delta: f64| {
        if delta > 0.0 {
            ((cell as f64 + 1.0) - start) / delta
        } else if delta < 0.0 {
            (cell as f64 - start) / delta
        } else {
            f64::INFINITY
        }
    };
    let mut t_max_x = boundary(from.0, i, dx);
    let mut t_max_y = boundary(from.1, j, dy);
    let t_delta_x = if dx == 0.0 { f64::INFINITY } else { 1.0 / dx.abs() };
    let t_delta_y = if dy == 0.0 { f64::INFINITY } else { 1.0 / dy.abs() };
    let steps = (end_i - i).unsigned_abs() + (end_j - j).unsigned_abs();
    visit((i, j));
    for _ in 0..steps {
        if t_max_x < t_max_y {
            i += step_i;
            t_max_x += t_delta_x;
        } else {
            j += step_j;
            t_max_y += t_delta_y;
        }
        visit((i, j));
        if (i, j) == (end_i, end_j) {
            break;
        }
    }
}

/// Line and column (1-based, columns in characters) of a byte offset in `text`.
pub(crate) fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before.get(line_start..).map_or(0, |s| s.chars().count()) + 1;
    (line, column)
}

/// What is wrong with a shape.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeError {
    /// The room has no walls and no boxes.
    #[error("a room needs at least one [[wall]] or [[box]]")]
    NoShapes,
    /// Fewer than three distinct vertices: not a closed polygon.
    #[error("unclosed polygon: {count} distinct vertices, a closed polygon needs at least 3")]
    TooFewVertices {
        /// Distinct vertices given.
        count: usize,
    },
    /// The shape says `closed = false`.
    #[error("unclosed polygon: shapes must be closed (draw a partition as a thin box)")]
    Unclosed,
    /// A coordinate is NaN or infinite.
    #[error("a coordinate is not a finite number")]
    NonFinite,
    /// A rectangle's size is zero or negative.
    #[error("size must be positive in both directions")]
    NonPositiveSize,
    /// A reflectance outside 0–1.
    #[error("reflectance {0} is outside 0–1")]
    ReflectanceOutOfRange(f64),
    /// A reflectance name other than `white` and `gray`.
    #[error("unknown reflectance {0:?}: use \"white\" (0.90), \"gray\" (0.18) or a number 0–1")]
    UnknownReflectance(String),
    /// The per-edge reflectance list has the wrong length.
    #[error("edge_reflectance has {given} entries but the polygon has {edges} edges")]
    EdgeCount {
        /// Edges of the polygon.
        edges: usize,
        /// Entries given.
        given: usize,
    },
    /// Two edges cross or touch (or an edge has zero length: `first == second`).
    #[error("the polygon intersects itself: edges {first} and {second} meet")]
    SelfIntersection {
        /// The first edge (0-based: from vertex `first` to `first + 1`).
        first: usize,
        /// The second edge.
        second: usize,
    },
    /// Neither `points` nor `center` and `size` is given, or both.
    #[error("give either `points` or `center` and `size`")]
    Geometry,
}

/// What is wrong with a room file.
#[derive(Debug, Clone, PartialEq)]
pub enum RoomErrorKind {
    /// The file cannot be read.
    Io(String),
    /// Not valid TOML, an unknown key, or a value of the wrong type (the parser's message).
    Syntax(String),
    /// A shape that is not a valid closed polygon.
    Shape(ShapeError),
}

impl fmt::Display for RoomErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io(message) | Self::Syntax(message) => f.write_str(message),
            Self::Shape(e) => e.fmt(f),
        }
    }
}

/// An error in a room file, at a line and column (1-based; 0 when there is no position, as
/// for a file that cannot be read).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}, column {column}: {kind}")]
pub struct RoomFileError {
    /// Line, 1-based.
    pub line: usize,
    /// Column, 1-based, in characters.
    pub column: usize,
    /// What is wrong.
    pub kind: RoomErrorKind,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRoom {
    name: Option<String>,
    #[serde(default)]
    wall: Vec<Spanned<RawShape>>,
    #[serde(default, rename = "box")]
    boxes: Vec<Spanned<RawShape>>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawReflectance {
    Name(String),
    Value(f64),
}

impl RawReflectance {
    fn value(&self) -> Result<f64, ShapeError> {
        match self {
            Self::Name(name) if name == "white" => Ok(WHITE),
            Self::Name(name) if name == "gray" || name == "grey" => Ok(GRAY),
            Self::Name(name) => Err(ShapeError::UnknownReflectance(name.clone())),
            Self::Value(v) if (0.0..=1.0).contains(v) => Ok(*v),
            Self::Value(v) => Err(ShapeError::ReflectanceOutOfRange(*v)),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawShape {
    name: Option<String>,
    reflectance: Option<Spanned<RawReflectance>>,
    edge_reflectance: Option<Spanned<Vec<Spanned<RawReflectance>>>>,
    points: Option<Spanned<Vec<[f64; 2]>>>,
    center: Option<Spanned<[f64; 2]>>,
    size: Option<Spanned<[f64; 2]>>,
    yaw_deg: Option<f64>,
    closed: Option<Spanned<bool>>,
}

type Located<T> = Result<T, (Option<usize>, RoomErrorKind)>;

fn at<T>(span: &Spanned<T>) -> impl FnOnce(ShapeError) -> (Option<usize>, RoomErrorKind) + use<T> {
    let start = span.span().start;
    move |e| (Some(start), RoomErrorKind::Shape(e))
}

impl RawShape {
    fn into_shape(self, kind: ShapeKind, default_name: String) -> Located<Shape> {
        if let Some(closed) = &self.closed
            && !*closed.get_ref()
        {
            return Err(at(closed)(ShapeError::Unclosed));
        }
        let vertices = match (&self.points, &self.center, &self.size) {
            (Some(points), None, None) => {
                let vertices = close_vertices(
                    points.get_ref().iter().map(|&[x, y]| Point2::new(x, y)).collect(),
                );
                if vertices.len() < 3 {
                    return Err(at(points)(ShapeError::TooFewVertices { count: vertices.len() }));
                }
                if vertices.iter().any(|v| !(v.x.is_finite() && v.y.is_finite())) {
                    return Err(at(points)(ShapeError::NonFinite));
                }
                vertices
            }
            (None, Some(center), Some(size)) => {
                let s = *size.get_ref();
                if !(s[0] > 0.0 && s[1] > 0.0 && s.iter().all(|v| v.is_finite())) {
                    return Err(at(size)(ShapeError::NonPositiveSize));
                }
                let [x, y] = *center.get_ref();
                if !(x.is_finite() && y.is_finite()) {
                    return Err(at(center)(ShapeError::NonFinite));
                }
                rectangle_vertices(Point2::new(x, y), s, self.yaw_deg.unwrap_or(0.0).to_radians())
            }
            _ => return Err((None, RoomErrorKind::Shape(ShapeError::Geometry))),
        };
        let uniform = match &self.reflectance {
            Some(r) => r.get_ref().value().map_err(at(r))?,
            None => WHITE,
        };
        let edge_reflectance = match &self.edge_reflectance {
            Some(list) => {
                if list.get_ref().len() != vertices.len() {
                    return Err(at(list)(ShapeError::EdgeCount {
                        edges: vertices.len(),
                        given: list.get_ref().len(),
                    }));
                }
                list.get_ref().iter().map(|r| r.get_ref().value().map_err(at(r))).collect::<Result<
                    Vec<_>,
                    _,
                >>(
                )?
            }
            None => vec![uniform; vertices.len()],
        };
        let shape =
            Shape { name: self.name.unwrap_or(default_name), kind, vertices, edge_reflectance };
        let geometry_at = self.points.as_ref().map(|p| p.span().start);
        shape.check().map_err(|e| (geometry_at, RoomErrorKind::Shape(e)))?;
        Ok(shape)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_column_should_count_from_one() {
        assert_eq!(line_column("ab\ncd", 0), (1, 1));
        assert_eq!(line_column("ab\ncd", 4), (2, 2));
        assert_eq!(line_column("ab\ncd", 99), (2, 3));
    }

    #[test]
    fn traverse_should_visit_a_connected_run_of_cells() {
        let mut cells = Vec::new();
        traverse_cells((0.5, 0.5), (3.5, 1.5), |c| cells.push(c));
        assert_eq!(cells.first(), Some(&(0, 0)));
        assert_eq!(cells.last(), Some(&(3, 1)));
        for pair in cells.windows(2) {
            let d = (pair[1].0 - pair[0].0).abs() + (pair[1].1 - pair[0].1).abs();
            assert_eq!(d, 1);
        }
    }

    #[test]
    fn cast_should_hit_the_nearest_wall() {
        let room = Room::default();
        let hit = room.cast(Point2::new(1.5, 1.0), 0.0, 5.0).unwrap();
        assert!((hit.range_m - 1.5).abs() < 1e-9, "{hit:?}");
        assert_eq!(hit.surface, Surface { shape: 0, edge: 1 });
        assert!((hit.reflectance - GRAY).abs() < 1e-12);
        assert!(hit.incidence_rad.abs() < 1e-9);
        assert!(room.cast(Point2::new(1.5, 1.0), 0.0, 1.0).is_none());
    }
}
