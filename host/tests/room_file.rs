//! Room files, the built-in room, ray casting and the ground truth of walls.

// Reason: in the test helpers too, a failed unwrap is a failed test, with its location.
#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::Path;

use emr_host::room::{GRAY, Room, RoomErrorKind, ShapeError, ShapeKind, WHITE};
use nalgebra::Point2;

#[test]
fn default_room_file_should_equal_the_built_in_room() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/rooms/default.toml");
    let from_file = Room::from_file(&path).unwrap();
    let built_in = Room::default();
    assert_eq!(from_file.shapes().len(), built_in.shapes().len());
    for (a, b) in from_file.shapes().iter().zip(built_in.shapes()) {
        assert_eq!((&a.name, a.kind, &a.edge_reflectance), (&b.name, b.kind, &b.edge_reflectance));
        for (p, q) in a.vertices.iter().zip(&b.vertices) {
            assert!((p - q).norm() < 1e-12, "{} {p} {q}", a.name);
        }
    }
}

#[test]
fn default_room_should_be_seen_from_its_free_points() {
    let room = Room::default();
    // From a 0.25 m lattice of free points, a 20–150 cm ranger sees something in most
    // directions of a full turn.
    for i in 1..12 {
        for j in 1..10 {
            let p = Point2::new(f64::from(i) * 0.25, f64::from(j) * 0.25);
            if !room.is_free_with_clearance(p, 0.2) {
                continue;
            }
            let seen = (0..200)
                .filter(|k| {
                    let heading = f64::from(*k) * std::f64::consts::TAU / 200.0;
                    room.cast(p, heading, 1.5).is_some_and(|h| h.range_m >= 0.2)
                })
                .count();
            assert!(seen >= 60, "{p}: {seen}");
        }
    }
    assert!(room.is_free(Point2::new(1.5, 1.25)));
    assert!(!room.is_free(Point2::new(0.75, 1.85))); // in the crate
    assert!(!room.is_free(Point2::new(3.5, 1.0))); // outside
    assert!(room.is_inside(Point2::new(0.75, 1.85)));
}

#[test]
fn cast_should_report_surface_and_reflectance() {
    let room = Room::default();
    let hit = room.cast(Point2::new(0.75, 1.0), std::f64::consts::FRAC_PI_2, 2.0).unwrap();
    assert!((hit.range_m - 0.7).abs() < 1e-9); // the crate's south face at y = 1.7
    assert_eq!(room.shapes()[hit.surface.shape].name, "crate");
    assert_eq!(hit.reflectance, GRAY);
    let hit = room.cast(Point2::new(1.5, 1.0), -std::f64::consts::FRAC_PI_2, 2.0).unwrap();
    assert!((hit.range_m - 1.0).abs() < 1e-9);
    assert_eq!(hit.reflectance, WHITE);
    let slanted = room.cast(Point2::new(1.5, 1.0), -std::f64::consts::FRAC_PI_4, 5.0).unwrap();
    assert!((slanted.incidence_rad - std::f64::consts::FRAC_PI_4).abs() < 1e-9);
}

#[test]
fn wall_cells_should_follow_the_cell_size() {
    let room = Room::default();
    let coarse = room.wall_cells(0.10, Point2::origin());
    let fine = room.wall_cells(0.05, Point2::origin());
    assert!(fine.len() > coarse.len() * 3 / 2);
    // The outline's south wall lies on y = 0: cells of row 0 (and row -1 where it touches).
    assert!(fine.contains(&(30, 0)) || fine.contains(&(30, -1)));
    assert!(!fine.contains(&(30, 25)));
    assert!(room.wall_cells(0.0, Point2::origin()).is_empty());
}

fn error_of(text: &str) -> (usize, usize, RoomErrorKind) {
    let e = Room::from_toml_str(text).unwrap_err();
    (e.line, e.column, e.kind)
}

const WALL: &str = "[[wall]]\npoints = [[0, 0], [2, 0], [2, 2], [0, 2]]\n";

#[test]
fn room_errors_should_name_the_line() {
    // Unknown key.
    let (line, column, kind) = error_of(&format!("{WALL}colour = \"red\"\n"));
    assert_eq!((line, column), (3, 1));
    assert!(matches!(kind, RoomErrorKind::Syntax(ref m) if m.contains("unknown field")), "{kind}");
    // Negative size.
    let (line, _, kind) =
        error_of(&format!("{WALL}\n[[box]]\ncenter = [1, 1]\nsize = [0.3, -0.2]\n"));
    assert_eq!(line, 6);
    assert_eq!(kind, RoomErrorKind::Shape(ShapeError::NonPositiveSize));
    // Reflectance outside 0–1, and an unknown name.
    let (line, _, kind) = error_of(&format!("{WALL}reflectance = 1.5\n"));
    assert_eq!((line, kind), (3, RoomErrorKind::Shape(ShapeError::ReflectanceOutOfRange(1.5))));
    let (line, _, kind) =
        error_of(&format!("{WALL}edge_reflectance = [\"white\", \"pink\", 0.5, 0.2]\n"));
    assert_eq!(line, 3);
    assert_eq!(kind, RoomErrorKind::Shape(ShapeError::UnknownReflectance("pink".into())));
    let (line, _, kind) = error_of(&format!("{WALL}edge_reflectance = [\"white\"]\n"));
    assert_eq!(
        (line, kind),
        (3, RoomErrorKind::Shape(ShapeError::EdgeCount { edges: 4, given: 1 }))
    );
    // Unclosed polygons.
    let (line, _, kind) = error_of(&format!("{WALL}closed = false\n"));
    assert_eq!((line, kind), (3, RoomErrorKind::Shape(ShapeError::Unclosed)));
    let (line, _, kind) = error_of("name = \"x\"\n\n[[box]]\npoints = [[0, 0], [1, 0], [0, 0]]\n");
    assert_eq!((line, kind), (4, RoomErrorKind::Shape(ShapeError::TooFewVertices { count: 2 })));
    // A bow tie.
    let (line, _, kind) =
        error_of("[[box]]\nreflectance = \"gray\"\npoints = [[0, 0], [1, 1], [1, 0], [0, 1]]\n");
    assert_eq!(line, 3);
    assert!(matches!(kind, RoomErrorKind::Shape(ShapeError::SelfIntersection { .. })), "{kind}");
    // Both geometries, syntax errors, wrong types, an empty room.
    let (line, _, _) = error_of(&format!(
        "{WALL}\n[[box]]\npoints = [[0, 0], [1, 0], [1, 1]]\ncenter = [1, 1]\nsize = [1, 1]\n"
    ));
    assert_eq!(line, 4);
    let (line, _, _) = error_of(&format!("{WALL}\n[[box]\n"));
    assert_eq!(line, 4);
    let (line, _, _) = error_of("[[box]]\npoints = [[0, 0], [1, \"a\"], [1, 1]]\n");
    assert_eq!(line, 2);
    let (line, _, kind) = error_of("name = \"empty\"\n");
    assert_eq!((line, kind), (1, RoomErrorKind::Shape(ShapeError::NoShapes)));
    // And the message carries the position.
    let message =
        Room::from_toml_str(&format!("{WALL}reflectance = -1\n")).unwrap_err().to_string();
    assert!(message.starts_with("line 3, column 15:"), "{message}");
}

#[test]
fn closing_vertex_should_be_optional() {
    let open = Room::from_toml_str(WALL).unwrap();
    let closed =
        Room::from_toml_str("[[wall]]\npoints = [[0, 0], [2, 0], [2, 2], [0, 2], [0, 0]]\n")
            .unwrap();
    assert_eq!(open.shapes()[0].vertices, closed.shapes()[0].vertices);
    assert_eq!(open.shapes()[0].kind, ShapeKind::Wall);
}
