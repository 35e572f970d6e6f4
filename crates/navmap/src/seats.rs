//! Seats and surfaces found from the scene Gaussians alone: horizontal supports at sitting height (0.35-0.65 m by
//! default) that are big enough, free above, reachable from a walkable cell and, when there is a backrest, faced
//! away from it; and horizontal surfaces at table height (0.6-1.1 m) that a hand can reach from a walkable cell.
//!
//! 1. Columns: the opacity-filtered, floater-free centres (nav frame) between 0.25 m and the highest height any
//!    test looks at are sorted into the top-down grid's cells, by height within a cell.
//! 2. Support level of a cell for a band `[lo, hi]` with free height `f`: the highest centre height `h` in the band
//!    such that at most a quarter as many centres lie in `(h + 5 cm, h + f]` as in the support layer `[h − 3 cm, h]`
//!    (a seat needs `f` = 0.9 m of free space above it for the sitter's trunk and head, a table 0.3 m). A column
//!    through a wall or a backrest has no level: it is never free above.
//! 3. Candidate cells are grouped 8-connected where neighbouring levels differ by at most 4 cm. A group is kept when
//!    its width (its narrowest extent over directions 5° apart, so a slanted strip is as narrow as it is at any
//!    angle to the grid; measured between cell centres) is at least the band's minimum (0.30 m for a seat, so an
//!    armrest is none; 0.40 m for a surface, so a sofa's back is none) and its area too (0.09 m² for a seat,
//!    0.25 m² for a surface: a stool's top is no table); its height is the median level, its point the centroid,
//!    its axis across the narrowest direction.
//! 4. Seats: backrest cells are those within 15 cm outside the group whose columns hold centres between
//!    `h + 0.15` and `h + 0.7` m; when they are at least 3 and lie mostly to one side (the mean of their unit
//!    directions from the centroid is at least 0.3 long) the seat has a backrest and faces away from it (armrests on
//!    both sides cancel out). The approach is the walkable cell within [`SeatParams::reach_m`] of the seat point that
//!    is nearest, counted `d·(1.5 − cos θ)` against the facing so the front is preferred; a seat without a backrest
//!    faces its approach. A seat without an approach is not reachable and is dropped.
//! 5. Surfaces: kept when a walkable cell lies within [`SeatParams::surface_reach_m`] of one of their cells (the
//!    nearest such cell is the approach).

use crate::GridSpec;

/// What makes a seat or a surface (metres); stored with the navmap's parameters.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SeatParams {
    /// Seat heights.
    pub seat_band: [f64; 2],
    /// Free height needed above a seat.
    pub seat_free_m: f64,
    /// Smallest seat area.
    pub seat_area_m2: f64,
    /// Table heights.
    pub surface_band: [f64; 2],
    /// Free height needed above a surface.
    pub surface_free_m: f64,
    /// Smallest surface area.
    pub surface_area_m2: f64,
    /// Smallest width of a seat and of a surface (the spread of their cells' centres across the narrowest
    /// direction, which is the true width give or take a cell).
    pub seat_width_m: f64,
    pub surface_width_m: f64,
    /// How far from the seat point its approach may be.
    pub reach_m: f64,
    /// How far from a surface's edge a walkable cell may be.
    pub surface_reach_m: f64,
}

impl Default for SeatParams {
    fn default() -> Self {
        SeatParams {
            seat_band: [0.35, 0.65],
            seat_free_m: 0.9,
            seat_area_m2: 0.09,
            surface_band: [0.6, 1.1],
            surface_free_m: 0.3,
            surface_area_m2: 0.25,
            seat_width_m: 0.30,
            surface_width_m: 0.40,
            reach_m: 1.0,
            surface_reach_m: 0.6,
        }
    }
}

impl SeatParams {
    pub fn validate(&self) -> Result<(), String> {
        let bands = [("seat", self.seat_band), ("surface", self.surface_band)];
        for (name, [lo, hi]) in bands {
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
                return Err(format!("the {name} band must satisfy 0 < low < high, not {lo}..{hi} m"));
            }
        }
        for v in [
            self.seat_free_m,
            self.seat_area_m2,
            self.surface_free_m,
            self.surface_area_m2,
            self.seat_width_m,
            self.surface_width_m,
            self.reach_m,
            self.surface_reach_m,
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("seat parameters must be positive, not {v}"));
            }
        }
        Ok(())
    }

    fn top(&self) -> f64 {
        (self.seat_band[1] + self.seat_free_m).max(self.surface_band[1] + self.surface_free_m).max(self.seat_band[1] + 0.7)
    }
}

/// A seat found in the scene (nav frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Seat {
    /// The centroid of the seat's top.
    pub point: [f64; 2],
    /// The seat's height above the floor.
    pub height: f64,
    /// Unit direction a sitter faces.
    pub facing: [f64; 2],
    pub backrest: bool,
    /// The walkable point a sitter comes from.
    pub approach: [f64; 2],
    /// Extents along and across the principal axis.
    pub size: [f64; 2],
    pub area_m2: f64,
}

/// A horizontal surface at table height (nav frame): an oriented rectangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    pub centre: [f64; 2],
    pub height: f64,
    /// Unit principal axis; the second axis is it turned by +90°.
    pub axis: [f64; 2],
    /// Half extents along the two axes.
    pub half: [f64; 2],
    /// The nearest walkable point.
    pub approach: [f64; 2],
    pub area_m2: f64,
}

/// Centres sorted into grid cells by height: cell `i`'s heights are `z[start[i]..start[i + 1]]`, ascending.
struct Columns {
    start: Vec<u32>,
    z: Vec<f32>,
}

impl Columns {
    fn new(spec: &GridSpec, centres: &[[f32; 3]], lo: f64, hi: f64) -> Columns {
        let cell_of = |c: &[f32; 3]| {
            let z = c[2] as f64;
            if !(lo..=hi).contains(&z) {
                return None;
            }
            spec.cell_of(c[0] as f64, c[1] as f64).map(|(ix, iy)| iy * spec.width + ix)
        };
        let mut start = vec![0u32; spec.len() + 1];
        for c in centres {
            if let Some(i) = cell_of(c) {
                start[i + 1] += 1;
            }
        }
        for i in 0..spec.len() {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut z = vec![0f32; start[spec.len()] as usize];
        for c in centres {
            if let Some(i) = cell_of(c) {
                z[fill[i] as usize] = c[2];
                fill[i] += 1;
            }
        }
        for i in 0..spec.len() {
            z[start[i] as usize..start[i + 1] as usize].sort_unstable_by(f32::total_cmp);
        }
        Columns { start, z }
    }

    fn of(&self, i: usize) -> &[f32] {
        &self.z[self.start[i] as usize..self.start[i + 1] as usize]
    }

    /// How many heights of cell `i` lie in `[a, b]` (`open_low`: `(a, b]`).
    fn count(&self, i: usize, a: f64, b: f64, open_low: bool) -> usize {
        let z = self.of(i);
        let first = if open_low { z.partition_point(|&v| v as f64 <= a) } else { z.partition_point(|&v| (v as f64) < a) };
        let last = z.partition_point(|&v| v as f64 <= b);
        last.saturating_sub(first)
    }

    /// The support level of cell `i` in `band` with `free` metres above it (see the module notes).
    fn level(&self, i: usize, band: [f64; 2], free: f64) -> Option<f64> {
        let z = self.of(i);
        let first = z.partition_point(|&v| (v as f64) < band[0]);
        let last = z.partition_point(|&v| v as f64 <= band[1]);
        for k in (first..last).rev() {
            let h = z[k] as f64;
            let support = self.count(i, h - 0.03, h, false);
            let above = self.count(i, h + 0.05, h + free, true);
            if 4 * above <= support {
                return Some(h);
            }
        }
        None
    }
}

/// One group of candidate cells: its cells, median height, centroid and principal extents.
struct Group {
    cells: Vec<usize>,
    height: f64,
    centroid: [f64; 2],
    axis: [f64; 2],
    extent: [f64; 2],
    /// Centre of the principal-axis rectangle.
    centre: [f64; 2],
}

fn groups(spec: &GridSpec, levels: &[Option<f64>]) -> Vec<Group> {
    let (w, h) = (spec.width, spec.height);
    let mut seen = vec![false; levels.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for s in 0..levels.len() {
        if seen[s] || levels[s].is_none() {
            continue;
        }
        seen[s] = true;
        stack.push(s);
        let mut cells = Vec::new();
        while let Some(i) = stack.pop() {
            cells.push(i);
            let (ix, iy) = ((i % w) as i64, (i / w) as i64);
            let Some(zi) = levels[i] else { continue };
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (nx, ny) = (ix + dx, iy + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    if !seen[j] && levels[j].is_some_and(|zj| (zj - zi).abs() <= 0.04) {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        cells.sort_unstable();
        let mut hs: Vec<f64> = cells.iter().filter_map(|&i| levels[i]).collect();
        hs.sort_unstable_by(f64::total_cmp);
        let height = hs[hs.len() / 2];
        let pts: Vec<[f64; 2]> = cells.iter().map(|&i| spec.centre(i % w, i / w)).collect();
        let n = pts.len() as f64;
        let m = [pts.iter().map(|p| p[0]).sum::<f64>() / n, pts.iter().map(|p| p[1]).sum::<f64>() / n];
        let proj = |p: &[f64; 2], a: [f64; 2]| (p[0] - m[0]) * a[0] + (p[1] - m[1]) * a[1];
        let range =
            |a: [f64; 2]| pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(proj(p, a)), hi.max(proj(p, a))));
        // The narrowest direction over 36 angles (a rotating caliper in 5° steps): the width, at any angle to the
        // grid; the axis is across it.
        let mut best = (f64::INFINITY, [1.0, 0.0]);
        for k in 0..36 {
            let t = (k as f64 * 5.0).to_radians();
            let v = [-t.sin(), t.cos()];
            let (lo, hi) = range(v);
            if hi - lo < best.0 - 1e-9 {
                best = (hi - lo, v);
            }
        }
        let v = best.1;
        let u = [v[1], -v[0]];
        let ((u0, u1), (v0, v1)) = (range(u), range(v));
        let (cu, cv) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0);
        let (along, across) = (u1 - u0 + spec.cell, v1 - v0 + spec.cell);
        out.push(Group {
            cells,
            height,
            centroid: m,
            axis: u,
            extent: [along, across],
            centre: [m[0] + cu * u[0] + cv * v[0], m[1] + cu * u[1] + cv * v[1]],
        });
    }
    out
}

/// The centre of the walkable cell nearest `p` within `reach` by the score `d·(1.5 − cos θ)` against `facing`
/// (plain distance without one).
pub fn approach(spec: &GridSpec, walkable: &[u8], p: [f64; 2], reach: f64, facing: Option<[f64; 2]>) -> Option<[f64; 2]> {
    let r = (reach / spec.cell).ceil() as i64;
    let (cx, cy) = (((p[0] - spec.origin[0]) / spec.cell).floor() as i64, ((p[1] - spec.origin[1]) / spec.cell).floor() as i64);
    let mut best: Option<(f64, [f64; 2])> = None;
    for iy in (cy - r).max(0)..=(cy + r).min(spec.height as i64 - 1) {
        for ix in (cx - r).max(0)..=(cx + r).min(spec.width as i64 - 1) {
            let (ix, iy) = (ix as usize, iy as usize);
            if walkable[iy * spec.width + ix] == 0 {
                continue;
            }
            let c = spec.centre(ix, iy);
            let d = (c[0] - p[0]).hypot(c[1] - p[1]);
            if d > reach {
                continue;
            }
            let score = match facing {
                Some(f) if d > 1e-9 => d * (1.5 - ((c[0] - p[0]) * f[0] + (c[1] - p[1]) * f[1]) / d),
                _ => d,
            };
            if best.is_none_or(|b| score < b.0) {
                best = Some((score, c));
            }
        }
    }
    best.map(|b| b.1)
}

/// Backrest of a seat group: the mean unit direction from the centroid to the backrest cells, when there is one.
fn backrest(spec: &GridSpec, cols: &Columns, g: &Group) -> Option<[f64; 2]> {
    let w = spec.width;
    let ring = (0.15 / spec.cell).ceil() as i64;
    let mut member = std::collections::HashSet::with_capacity(g.cells.len());
    member.extend(g.cells.iter().copied());
    let mut near = std::collections::BTreeSet::new();
    for &i in &g.cells {
        let (ix, iy) = ((i % w) as i64, (i / w) as i64);
        for dy in -ring..=ring {
            for dx in -ring..=ring {
                let (nx, ny) = (ix + dx, iy + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= spec.height as i64 {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if !member.contains(&j) {
                    near.insert(j);
                }
            }
        }
    }
    let (mut sum, mut n) = ([0.0f64; 2], 0usize);
    for j in near {
        if cols.count(j, g.height + 0.15, g.height + 0.7, false) == 0 {
            continue;
        }
        let c = spec.centre(j % w, j / w);
        let (dx, dy) = (c[0] - g.centroid[0], c[1] - g.centroid[1]);
        let d = dx.hypot(dy).max(1e-9);
        sum = [sum[0] + dx / d, sum[1] + dy / d];
        n += 1;
    }
    if n < 3 {
        return None;
    }
    let mean = [sum[0] / n as f64, sum[1] / n as f64];
    let len = mean[0].hypot(mean[1]);
    (len >= 0.3).then(|| [mean[0] / len, mean[1] / len])
}

/// Seats and surfaces of the nav-frame `centres` on the grid `spec` with its `walkable` mask (see the module notes).
pub fn find(spec: &GridSpec, centres: &[[f32; 3]], walkable: &[u8], p: &SeatParams) -> (Vec<Seat>, Vec<Surface>) {
    let lo = p.seat_band[0].min(p.surface_band[0]) - 0.05;
    let cols = Columns::new(spec, centres, lo, p.top());
    let cell_area = spec.cell * spec.cell;
    let big = |g: &Group, width: f64, area: f64| g.extent[1] - spec.cell >= width && g.cells.len() as f64 * cell_area >= area;

    let levels: Vec<Option<f64>> = (0..spec.len()).map(|i| cols.level(i, p.seat_band, p.seat_free_m)).collect();
    let mut seats = Vec::new();
    for g in groups(spec, &levels) {
        if !big(&g, p.seat_width_m, p.seat_area_m2) {
            continue;
        }
        let back = backrest(spec, &cols, &g);
        let facing = back.map(|b| [-b[0], -b[1]]);
        let Some(appr) = approach(spec, walkable, g.centroid, p.reach_m, facing) else { continue };
        let facing = facing.unwrap_or_else(|| {
            let (dx, dy) = (appr[0] - g.centroid[0], appr[1] - g.centroid[1]);
            let d = dx.hypot(dy).max(1e-9);
            [dx / d, dy / d]
        });
        seats.push(Seat {
            point: g.centroid,
            height: g.height,
            facing,
            backrest: back.is_some(),
            approach: appr,
            size: g.extent,
            area_m2: g.cells.len() as f64 * cell_area,
        });
    }

    let levels: Vec<Option<f64>> = (0..spec.len()).map(|i| cols.level(i, p.surface_band, p.surface_free_m)).collect();
    let mut surfaces = Vec::new();
    for g in groups(spec, &levels) {
        if !big(&g, p.surface_width_m, p.surface_area_m2) {
            continue;
        }
        let mut best: Option<(f64, [f64; 2])> = None;
        for &i in &g.cells {
            let c = spec.centre(i % spec.width, i / spec.width);
            if let Some(a) = approach(spec, walkable, c, p.surface_reach_m, None) {
                let d = (a[0] - c[0]).hypot(a[1] - c[1]);
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, a));
                }
            }
        }
        let Some((_, appr)) = best else { continue };
        surfaces.push(Surface {
            centre: g.centre,
            height: g.height,
            axis: g.axis,
            half: [g.extent[0] / 2.0, g.extent[1] / 2.0],
            approach: appr,
            area_m2: g.cells.len() as f64 * cell_area,
        });
    }
    (seats, surfaces)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A seat 0.5 x 0.5 m at 0.45 m with a backrest on its +y side, a 1 x 0.8 m table at 0.75 m, on a walkable
    /// floor.
    #[test]
    fn a_chair_with_a_backrest_faces_away_from_it_and_a_table_is_a_surface() {
        let spec = GridSpec { origin: [0.0, 0.0], cell: 0.05, width: 80, height: 60 };
        let mut centres = Vec::new();
        let grid = |x0: f64, x1: f64, y0: f64, y1: f64, z: f64, out: &mut Vec<[f32; 3]>| {
            let mut x = x0;
            while x <= x1 {
                let mut y = y0;
                while y <= y1 {
                    out.push([x as f32, y as f32, z as f32]);
                    y += 0.02;
                }
                x += 0.02;
            }
        };
        grid(1.0, 1.5, 1.0, 1.46, 0.45, &mut centres);
        for k in 0..20 {
            grid(1.0, 1.5, 1.48, 1.5, 0.45 + 0.02 * k as f64, &mut centres);
        }
        grid(2.5, 3.5, 1.0, 1.8, 0.75, &mut centres);
        let mut walkable = vec![1u8; spec.len()];
        for iy in 0..spec.height {
            for ix in 0..spec.width {
                let c = spec.centre(ix, iy);
                let near = |x0: f64, x1: f64, y0: f64, y1: f64| c[0] > x0 - 0.3 && c[0] < x1 + 0.3 && c[1] > y0 - 0.3 && c[1] < y1 + 0.3;
                if near(1.0, 1.5, 1.0, 1.5) || near(2.5, 3.5, 1.0, 1.8) {
                    walkable[iy * spec.width + ix] = 0;
                }
            }
        }
        let (seats, surfaces) = find(&spec, &centres, &walkable, &SeatParams::default());
        assert_eq!(seats.len(), 1, "{seats:?}");
        let s = seats[0];
        assert!((s.height - 0.45).abs() < 0.01 && s.backrest, "{s:?}");
        assert!((s.point[0] - 1.25).abs() < 0.05 && (s.point[1] - 1.23).abs() < 0.05, "{s:?}");
        assert!(s.facing[1] < -0.95, "faces away from the backrest: {s:?}");
        assert!(s.approach[1] < 1.0, "approached from the front: {s:?}");
        assert_eq!(surfaces.len(), 1, "{surfaces:?}");
        let t = surfaces[0];
        assert!((t.height - 0.75).abs() < 0.01 && (t.centre[0] - 3.0).abs() < 0.05 && (t.centre[1] - 1.4).abs() < 0.05, "{t:?}");
        assert!((t.half[0].max(t.half[1]) - 0.5).abs() < 0.06 && (t.half[0].min(t.half[1]) - 0.4).abs() < 0.06, "{t:?}");
        // Something above the seat (a shelf at 1 m) makes it no seat; nothing walkable makes it unreachable.
        let mut shelf = centres.clone();
        grid(0.9, 1.6, 0.9, 1.6, 1.0, &mut shelf);
        assert!(find(&spec, &shelf, &walkable, &SeatParams::default()).0.is_empty());
        let (s2, t2) = find(&spec, &centres, &vec![0u8; spec.len()], &SeatParams::default());
        assert!(s2.is_empty() && t2.is_empty());
    }
}
