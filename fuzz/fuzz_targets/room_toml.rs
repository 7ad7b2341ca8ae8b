//! Room files: `emr_host::room::Room::from_toml_str`, and the geometry of an accepted room.
//!
//! Input: the file's text (invalid UTF-8 replaced).
//!
//! Checked: nothing panics; an error names a line and column inside the text; an accepted room
//! has shapes of at least three finite vertices with a reflectance in 0–1 per edge; from a set
//! of points (the vertices, the bounds' centre and a grid over the bounds) `is_free` and
//! `is_inside` answer, and `Room::cast` in 16 directions returns either nothing or a hit with a
//! finite range inside `1e-9 … max_range`, a real surface and its reflectance, an incidence in
//! 0 … π/2 and a point at that range; from a point well inside a wall outline of sensible
//! size, every ray meets a surface; `wall_cells` on a grid of about 64 cells across is
//! non-empty.
#![no_main]

use emr_host::room::{Room, ShapeKind, distance_to_segment};
use libfuzzer_sys::fuzz_target;
use nalgebra::Point2;

const DIRECTIONS: usize = 16;

/// The ray from `origin` along `heading` must be well-formed if it hits.
fn check_cast(room: &Room, origin: Point2<f64>, heading: f64, max_range: f64) -> bool {
    let Some(hit) = room.cast(origin, heading, max_range) else { return false };
    assert!(hit.range_m.is_finite() && (1e-9..=max_range).contains(&hit.range_m), "{hit:?}");
    let shape = &room.shapes()[hit.surface.shape];
    assert!(hit.surface.edge < shape.vertices.len(), "{hit:?}");
    assert_eq!(hit.reflectance, shape.edge_reflectance[hit.surface.edge]);
    assert!((0.0..=std::f64::consts::FRAC_PI_2).contains(&hit.incidence_rad), "{hit:?}");
    assert!(hit.point.x.is_finite() && hit.point.y.is_finite(), "{hit:?}");
    let distance = (hit.point - origin).norm();
    let scale = 1.0 + origin.coords.norm().max(hit.point.coords.norm());
    assert!((distance - hit.range_m).abs() <= 1e-9 * scale, "{hit:?} from {origin:?}");
    true
}

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let room = match Room::from_toml_str(&text) {
        Ok(room) => room,
        Err(error) => {
            let lines = text.split('\n').count();
            assert!(error.line >= 1 && error.line <= lines, "{error} (of {lines} lines)");
            assert!(error.column >= 1, "{error}");
            assert!(!error.to_string().is_empty());
            return;
        }
    };
    assert!(!room.shapes().is_empty());
    for shape in room.shapes() {
        assert!(shape.vertices.len() >= 3, "{shape:?}");
        assert_eq!(shape.vertices.len(), shape.edge_reflectance.len());
        assert!(shape.vertices.iter().all(|v| v.x.is_finite() && v.y.is_finite()));
        assert!(shape.edge_reflectance.iter().all(|r| (0.0..=1.0).contains(r)));
    }
    let (min, max) = room.bounds();
    assert!(min.x <= max.x && min.y <= max.y);
    let extent = (max - min).norm();
    if !extent.is_finite() {
        // Vertices near ±f64::MAX: the bounds overflow; the checks below need a finite span.
        return;
    }
    let center = nalgebra::center(&min, &max);
    let max_range = 2.0 * extent + 1.0;

    let mut origins: Vec<Point2<f64>> = vec![center];
    for i in 0..4 {
        for j in 0..4 {
            let (fx, fy) = ((f64::from(i) + 0.5) / 4.0, (f64::from(j) + 0.5) / 4.0);
            origins.push(Point2::new(min.x + fx * (max.x - min.x), min.y + fy * (max.y - min.y)));
        }
    }
    origins.extend(room.shapes().iter().flat_map(|s| s.vertices.iter().copied()).take(32));

    // Only rooms of robot size get the "a closed room always answers" check: at 1e-6 m or at
    // 1e6 m the cast's fixed tolerances (1e-15 for parallel rays) are not meant to hold.
    let sensible = (0.05..=1000.0).contains(&extent)
        && room.shapes().iter().all(|s| s.vertices.iter().all(|v| v.coords.norm() <= 1e4));
    for &origin in &origins {
        let free = room.is_free(origin);
        let inside = room.is_inside(origin);
        if room.shapes().iter().any(|s| s.kind == ShapeKind::Wall) {
            assert!(!free || inside, "free but outside every wall at {origin:?}");
        }
        let clearance = room
            .surfaces()
            .map(|(_, a, b, _)| distance_to_segment(origin, a, b))
            .fold(f64::INFINITY, f64::min);
        assert!(!clearance.is_nan());
        let _ = room.is_free_with_clearance(origin, 0.01);
        let enclosed = inside && sensible && clearance > 1e-6 * extent.max(1.0);
        for k in 0..DIRECTIONS {
            let heading = k as f64 * std::f64::consts::TAU / DIRECTIONS as f64 + 0.1;
            let hit = check_cast(&room, origin, heading, max_range);
            if enclosed && !hit {
                // A ray exactly through a vertex may slip between its two edges; a nudge
                // of the heading must then hit.
                let nudged = check_cast(&room, origin, heading + 1e-7, max_range)
                    || check_cast(&room, origin, heading - 1e-7, max_range);
                assert!(nudged, "no surface from {origin:?} inside a wall, heading {heading}");
            }
        }
    }

    if extent > 0.0 {
        let cell = extent / 64.0;
        let cells = room.wall_cells(cell, min);
        if cell.is_normal() {
            assert!(!cells.is_empty(), "no wall cells at cell size {cell}");
        }
    }
});
