//! Scan-to-map matching: a correlative search on a smoothed likelihood field, then a local
//! continuous refinement (after Olson 2009, "Real-time correlative scan matching", §III–IV).
//!
//! # Method
//!
//! 1. *Likelihood field.* Around the predicted pose, every map cell whose log-odds exceeds
//!    [`MatcherParams::occupied_log_odds`] spreads `exp(−d²/2σ²)` over a finer sampling grid
//!    ([`MatcherParams::field_resolution_m`]), keeping the largest value at each sample.
//!    `d` is the distance from the cell's centre and the spread is cut at 3σ, so an end point
//!    far from every wall adds nothing: outliers (a person walking by, a beam through a door)
//!    cannot pull the match, they only fail to help it. Two fields are built, a wide one
//!    ([`MatcherParams::sigma_coarse_m`]) for the search and a narrow one
//!    ([`MatcherParams::sigma_fine_m`]) for the refinement.
//! 2. *Score.* For a pose `T`, the mean field value at the scan's end points `T·pᵢ` minus a
//!    prior penalty `w · ½ m²`, where `m` is the Mahalanobis distance of `T` from the
//!    predicted pose under the odometry's uncertainty. The penalty is small: it decides
//!    between poses the scan cannot tell apart (a corridor seen at 1.5 m range is such a
//!    case) and otherwise leaves the decision to the scan.
//! 3. *Search.* Every heading in the window at a step that moves the farthest end point by
//!    one field sample, and for each heading every translation in the window at one field
//!    sample (so the translated points are a table shift). The best few candidates, at least
//!    one window step apart, go to:
//! 4. *Refinement.* A pattern search on the bilinearly interpolated narrow field: try ± a step
//!    in x, y and yaw, keep any improvement, halve the steps when none improves, stop at
//!    1 mm / 0.5 mrad.
//! 5. *Acceptance.* The match is used only if the scan has at least
//!    [`MatcherParams::min_points`] end points and the refined score reaches
//!    [`MatcherParams::min_score`]; otherwise the predicted pose stands.
//!
//! Everything is deterministic: fixed grids, fixed order, ties go to the candidate found first.

use nalgebra::{Point2, Vector2};

use super::grid::OccupancyGrid;
use super::pose::{Pose, pose, to_xy_yaw, wrap_angle};

/// Parameters of [`match_scan`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatcherParams {
    /// Largest half-width of the translation window around the predicted pose, metres (the
    /// window is three prior σ, at least 0.1 m unless this is smaller).
    pub window_m: f64,
    /// Largest half-width of the heading window, radians (three prior σ, at least 0.1 rad
    /// unless this is smaller).
    pub window_rad: f64,
    /// Sampling step of the likelihood field and of the translation search, metres.
    pub field_resolution_m: f64,
    /// σ of the search field, metres.
    pub sigma_coarse_m: f64,
    /// σ of the refinement field, metres.
    pub sigma_fine_m: f64,
    /// Weight `w` of the prior penalty `w · ½ m²`.
    pub prior_weight: f64,
    /// Fewest end points a scan needs to be matched.
    pub min_points: usize,
    /// Lowest refined score (mean field value less the penalty, 0–1) that is accepted.
    pub min_score: f64,
    /// Candidates of the search that are refined.
    pub candidates: usize,
    /// Log-odds above which a map cell counts as a wall for the field.
    pub occupied_log_odds: f32,
    /// Least fraction of the end points that must fall into explored space at the predicted
    /// pose for the scan to be matched.
    pub min_overlap: f64,
}

impl Default for MatcherParams {
    fn default() -> Self {
        Self {
            window_m: 0.4,
            window_rad: 0.4,
            field_resolution_m: 0.025,
            sigma_coarse_m: 0.06,
            sigma_fine_m: 0.03,
            prior_weight: 0.1,
            min_points: 8,
            min_score: 0.25,
            candidates: 4,
            occupied_log_odds: 0.0,
            min_overlap: 0.3,
        }
    }
}

/// Uncertainty of the predicted pose (1σ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorSigma {
    /// Position, metres (both axes).
    pub xy_m: f64,
    /// Heading, radians.
    pub yaw_rad: f64,
}

/// The result of [`match_scan`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchOutcome {
    /// The pose to insert the scan at: the refined pose if accepted, else the prediction.
    pub pose: Pose,
    /// The refined score (0 when the scan was not matched).
    pub score: f64,
    /// End points used.
    pub points: usize,
    /// Whether the match was accepted.
    pub accepted: bool,
}

/// A sampled likelihood field.
struct Field {
    /// World position of sample (0, 0).
    low: (f64, f64),
    resolution: f64,
    width: usize,
    height: usize,
    values: Vec<f32>,
}

/// Which samples of a field lie in known space: 1 where the map cell under the sample, or
/// one of its 8 neighbours, has any evidence; 0 in unexplored space.
fn known_mask(grid: &OccupancyGrid, field: &Field) -> Vec<f32> {
    let mut mask = vec![0.0f32; field.width * field.height];
    for y in 0..field.height {
        for x in 0..field.width {
            let world = Point2::new(
                field.low.0 + x as f64 * field.resolution,
                field.low.1 + y as f64 * field.resolution,
            );
            let (i, j) = grid.cell_of(world);
            let known = (-1..=1).any(|dj| (-1..=1).any(|di| grid.is_observed((i + di, j + dj))));
            if known {
                mask[y * field.width + x] = 1.0;
            }
        }
    }
    mask
}

impl Field {
    /// The field over the box `low..high` (world, metres) from the grid's wall cells.
    fn build(
        grid: &OccupancyGrid,
        low: (f64, f64),
        high: (f64, f64),
        resolution: f64,
        sigma: f64,
        threshold: f32,
    ) -> Option<Self> {
        let width = ((high.0 - low.0) / resolution).ceil() as usize + 1;
        let height = ((high.1 - low.1) / resolution).ceil() as usize + 1;
        if width == 0 || height == 0 || width > 4000 || height > 4000 {
            return None;
        }
        let mut field = Self { low, resolution, width, height, values: vec![0.0; width * height] };
        let reach = 3.0 * sigma;
        let radius = (reach / resolution).ceil() as i64;
        let c = grid.cell_m();
        let first = ((low.0 - reach) / c).floor() as i64;
        let last = ((high.0 + reach) / c).ceil() as i64;
        let bottom = ((low.1 - reach) / c).floor() as i64;
        let top = ((high.1 + reach) / c).ceil() as i64;
        let inverse = 1.0 / (2.0 * sigma * sigma);
        let mut walls = 0usize;
        for j in bottom..=top {
            for i in first..=last {
                if grid.log_odds((i, j)) <= threshold {
                    continue;
                }
                walls += 1;
                let center = grid.hit_mean((i, j));
                let si = ((center.x - low.0) / resolution).round() as i64;
                let sj = ((center.y - low.1) / resolution).round() as i64;
                for dj in -radius..=radius {
                    let y = sj + dj;
                    if y < 0 || y >= height as i64 {
                        continue;
                    }
                    for di in -radius..=radius {
                        let x = si + di;
                        if x < 0 || x >= width as i64 {
                            continue;
                        }
                        let px = low.0 + x as f64 * resolution - center.x;
                        let py = low.1 + y as f64 * resolution - center.y;
                        let d2 = px * px + py * py;
                        if d2 > reach * reach {
                            continue;
                        }
                        let value = (-d2 * inverse).exp() as f32;
                        let k = y as usize * width + x as usize;
                        if value > field.values[k] {
                            field.values[k] = value;
                        }
                    }
                }
            }
        }
        (walls > 0).then_some(field)
    }

    fn at(&self, x: i64, y: i64) -> f32 {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return 0.0;
        }
        self.values[y as usize * self.width + x as usize]
    }

    /// Bilinear interpolation at a world point.
    fn bilinear(&self, p: Point2<f64>) -> f64 {
        let gx = (p.x - self.low.0) / self.resolution;
        let gy = (p.y - self.low.1) / self.resolution;
        if !(gx.is_finite() && gy.is_finite()) {
            return 0.0;
        }
        let (x0, y0) = (gx.floor(), gy.floor());
        let (fx, fy) = (gx - x0, gy - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let v = |x, y| f64::from(self.at(x, y));
        v(x0, y0) * (1.0 - fx) * (1.0 - fy)
            + v(x0 + 1, y0) * fx * (1.0 - fy)
            + v(x0, y0 + 1) * (1.0 - fx) * fy
            + v(x0 + 1, y0 + 1) * fx * fy
    }
}

/// Refines the predicted pose of a scan against the map.
///
/// `points` are the scan's end points in the body frame (beams with a return only).
#[must_use]
pub fn match_scan(
    grid: &OccupancyGrid,
    points: &[Point2<f64>],
    predicted: &Pose,
    prior: PriorSigma,
    params: &MatcherParams,
) -> MatchOutcome {
    let rejected =
        MatchOutcome { pose: *predicted, score: 0.0, points: points.len(), accepted: false };
    let valid = params.field_resolution_m > 0.0
        && params.sigma_coarse_m > 0.0
        && params.sigma_fine_m > 0.0
        && params.window_m >= 0.0
        && params.window_rad >= 0.0
        && prior.xy_m > 0.0
        && prior.yaw_rad > 0.0;
    if !valid || points.len() < params.min_points.max(1) {
        return rejected;
    }
    // The window covers three prior σ, within the configured limits.
    let params = &MatcherParams {
        window_m: (3.0 * prior.xy_m).clamp(params.window_m.min(0.1), params.window_m),
        window_rad: (3.0 * prior.yaw_rad).clamp(params.window_rad.min(0.1), params.window_rad),
        ..*params
    };
    let [px, py, pyaw] = to_xy_yaw(predicted);
    let reach_m = points.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
    if !reach_m.is_finite() {
        return rejected;
    }
    let margin = reach_m + params.window_m + 3.0 * params.sigma_coarse_m;
    let low = (px - margin, py - margin);
    let high = (px + margin, py + margin);
    let resolution = params.field_resolution_m;
    let threshold = params.occupied_log_odds;
    let Some(coarse) = Field::build(grid, low, high, resolution, params.sigma_coarse_m, threshold)
    else {
        return rejected;
    };
    let Some(fine) = Field::build(grid, low, high, resolution, params.sigma_fine_m, threshold)
    else {
        return rejected;
    };
    let known = known_mask(grid, &coarse);
    let n = points.len() as f64;
    let known_at = |candidate: &Pose| {
        let mut count = 0.0;
        for p in points {
            let world = candidate * p;
            let x = ((world.x - coarse.low.0) / resolution).round() as i64;
            let y = ((world.y - coarse.low.1) / resolution).round() as i64;
            if x >= 0 && y >= 0 && x < coarse.width as i64 && y < coarse.height as i64 {
                count += f64::from(known[y as usize * coarse.width + x as usize]);
            }
        }
        count
    };
    // End points in unexplored space say nothing about the pose. Too few in known space at
    // the prediction: no match. Otherwise the score is the mean over the points in known
    // space, but never over fewer than there are at the prediction, so that a candidate
    // gains nothing by moving points out of the map.
    let known_predicted = known_at(predicted);
    if known_predicted < (params.min_overlap * n).max(params.min_points as f64) {
        return rejected;
    }
    let floor = known_predicted.max(1.0);
    let penalty = |dx: f64, dy: f64, dyaw: f64| {
        let m2 = (dx * dx + dy * dy) / (prior.xy_m * prior.xy_m)
            + (dyaw * dyaw) / (prior.yaw_rad * prior.yaw_rad);
        params.prior_weight * 0.5 * m2
    };

    // Search: headings, then translations as table shifts.
    let yaw_step = (resolution / reach_m.max(resolution)).min(params.window_rad.max(1e-3));
    let yaw_steps = (params.window_rad / yaw_step).ceil() as i64;
    let shift_steps = (params.window_m / resolution).round() as i64;
    let side = 2 * shift_steps + 1;
    let cells = usize::try_from(side * side).unwrap_or(1);
    let mut candidates: Vec<(f64, f64, f64, f64)> = Vec::new(); // (score, dx, dy, dyaw)
    let mut rotated: Vec<(i64, i64)> = Vec::with_capacity(points.len());
    let mut sums = vec![0.0f32; cells];
    let mut counts = vec![0.0f32; cells];
    for a in -yaw_steps..=yaw_steps {
        let dyaw = a as f64 * yaw_step;
        let (sin, cos) = (pyaw + dyaw).sin_cos();
        rotated.clear();
        for p in points {
            let wx = px + cos * p.x - sin * p.y;
            let wy = py + sin * p.x + cos * p.y;
            rotated.push((
                ((wx - coarse.low.0) / resolution).round() as i64,
                ((wy - coarse.low.1) / resolution).round() as i64,
            ));
        }
        sums.iter_mut().for_each(|s| *s = 0.0);
        counts.iter_mut().for_each(|s| *s = 0.0);
        for &(x, y) in &rotated {
            for sy in -shift_steps..=shift_steps {
                let row = ((sy + shift_steps) * side) as usize;
                let yy = y + sy;
                if yy < 0 || yy >= coarse.height as i64 {
                    continue;
                }
                let base = yy as usize * coarse.width;
                for sx in -shift_steps..=shift_steps {
                    let xx = x + sx;
                    if xx < 0 || xx >= coarse.width as i64 {
                        continue;
                    }
                    let k = base + xx as usize;
                    let slot = row + (sx + shift_steps) as usize;
                    sums[slot] += coarse.values[k];
                    counts[slot] += known[k];
                }
            }
        }
        for sy in -shift_steps..=shift_steps {
            for sx in -shift_steps..=shift_steps {
                let k = ((sy + shift_steps) * side + sx + shift_steps) as usize;
                let (dx, dy) = (sx as f64 * resolution, sy as f64 * resolution);
                let score =
                    f64::from(sums[k]) / f64::from(counts[k]).max(floor) - penalty(dx, dy, dyaw);
                insert_candidate(
                    &mut candidates,
                    (score, dx, dy, dyaw),
                    params,
                    resolution,
                    yaw_step,
                );
            }
        }
    }

    // Refinement of each candidate on the narrow field, within the search window.
    let fine_score = |dx: f64, dy: f64, dyaw: f64| {
        if dx.abs() > params.window_m + resolution
            || dy.abs() > params.window_m + resolution
            || dyaw.abs() > params.window_rad + yaw_step
        {
            return f64::NEG_INFINITY;
        }
        let candidate = pose(px + dx, py + dy, pyaw + dyaw);
        let (mut sum, mut count) = (0.0, 0.0);
        for p in points {
            let world = candidate * p;
            let x = ((world.x - fine.low.0) / resolution).round() as i64;
            let y = ((world.y - fine.low.1) / resolution).round() as i64;
            if x >= 0 && y >= 0 && x < fine.width as i64 && y < fine.height as i64 {
                count += f64::from(known[y as usize * fine.width + x as usize]);
            }
            sum += fine.bilinear(world);
        }
        sum / f64::max(count, floor) - penalty(dx, dy, dyaw)
    };
    let mut best: Option<(f64, f64, f64, f64)> = None;
    for &(_, dx, dy, dyaw) in &candidates {
        let refined = refine(&fine_score, (dx, dy, dyaw), resolution, yaw_step);
        if best.is_none_or(|b| refined.0 > b.0) {
            best = Some(refined);
        }
    }
    let Some((score, dx, dy, dyaw)) = best else {
        return rejected;
    };
    if score < params.min_score {
        return MatchOutcome { score, ..rejected };
    }
    MatchOutcome {
        pose: pose(px + dx, py + dy, wrap_angle(pyaw + dyaw)),
        score,
        points: points.len(),
        accepted: true,
    }
}

/// Keeps the best `params.candidates` poses that are at least a few steps apart.
fn insert_candidate(
    list: &mut Vec<(f64, f64, f64, f64)>,
    candidate: (f64, f64, f64, f64),
    params: &MatcherParams,
    resolution: f64,
    yaw_step: f64,
) {
    let wanted = params.candidates.max(1);
    if list.len() == wanted && list.last().is_some_and(|worst| worst.0 >= candidate.0) {
        return;
    }
    let near = |a: &(f64, f64, f64, f64)| {
        (a.1 - candidate.1).abs() <= 3.0 * resolution
            && (a.2 - candidate.2).abs() <= 3.0 * resolution
            && (a.3 - candidate.3).abs() <= 3.0 * yaw_step
    };
    if let Some(k) = list.iter().position(near) {
        if list[k].0 >= candidate.0 {
            return;
        }
        list.remove(k);
    }
    let at = list.iter().position(|a| a.0 < candidate.0).unwrap_or(list.len());
    list.insert(at, candidate);
    list.truncate(wanted);
}

/// Pattern search from `start`, maximising `score`; returns `(score, dx, dy, dyaw)`.
fn refine(
    score: &impl Fn(f64, f64, f64) -> f64,
    start: (f64, f64, f64),
    step_m: f64,
    step_rad: f64,
) -> (f64, f64, f64, f64) {
    let (mut x, mut y, mut yaw) = start;
    let mut best = score(x, y, yaw);
    let (mut sm, mut sr) = (step_m / 2.0, step_rad / 2.0);
    let mut evaluations = 0;
    while (sm > 0.001 || sr > 0.0005) && evaluations < 400 {
        let mut improved = false;
        for (ox, oy, oyaw) in [
            (sm, 0.0, 0.0),
            (-sm, 0.0, 0.0),
            (0.0, sm, 0.0),
            (0.0, -sm, 0.0),
            (0.0, 0.0, sr),
            (0.0, 0.0, -sr),
        ] {
            evaluations += 1;
            let value = score(x + ox, y + oy, yaw + oyaw);
            if value > best {
                best = value;
                (x, y, yaw) = (x + ox, y + oy, yaw + oyaw);
                improved = true;
            }
        }
        if !improved {
            sm /= 2.0;
            sr /= 2.0;
        }
    }
    (best, x, y, yaw)
}

/// The end points of a scan's returns in the body frame.
#[must_use]
pub fn end_points(beams: &[super::Beam], max_range_m: f64) -> Vec<Point2<f64>> {
    beams
        .iter()
        .filter_map(|b| {
            let r = b.range_m?;
            (r.is_finite() && r > 0.0 && r <= max_range_m && b.angle_rad.is_finite())
                .then(|| Point2::from(Vector2::new(r * b.angle_rad.cos(), r * b.angle_rad.sin())))
        })
        .collect()
}
