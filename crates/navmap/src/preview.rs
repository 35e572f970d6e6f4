//! A top-down picture of a navmap, north (+y) up, for checking a map at a glance.
//!
//! Colours: dark grey, no captured floor; dark red, obstacle (body band occupied); tan, floor closer than τ to an
//! obstacle; green to white, walkable floor shaded by clearance (white = 1.5 m or more beyond τ); magenta dots,
//! removed floaters (those over obstacle cells are not drawn); cyan outlines, table-height surfaces; orange discs,
//! seats, with a line the way a sitter faces (0.3 m) and a small disc at the approach; blue line, the route, with a
//! green start and a red goal disc.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::{NavError, NavMap};

const NO_FLOOR: [u8; 3] = [34, 34, 38];
const OBSTACLE: [u8; 3] = [128, 36, 28];
const TOO_CLOSE: [u8; 3] = [222, 184, 120];
const FLOATER: [u8; 3] = [230, 20, 230];
const ROUTE: [u8; 3] = [20, 80, 230];
const SEAT: [u8; 3] = [245, 140, 20];
const SURFACE: [u8; 3] = [20, 200, 220];

/// Puts one pixel, clipped to the picture.
type Put<'a> = dyn FnMut(&mut RgbImage, i64, i64, [u8; 3]) + 'a;

/// Pixels per cell: enough to make the picture about 800 pixels across, at most 8, and the picture at most 8192.
fn pixels_per_cell(width: usize, height: usize) -> u32 {
    let side = width.max(height).max(1);
    ((800 / side).clamp(1, 8) as u32).min((8192 / side).max(1) as u32)
}

/// Draw `map` (and `route`, when given) into an image.
pub fn draw(map: &NavMap, route: Option<&[[f64; 2]]>) -> RgbImage {
    let s = &map.spec;
    let k = pixels_per_cell(s.width, s.height);
    let (w, h) = (s.width as u32 * k, s.height as u32 * k);
    let mut img = RgbImage::new(w, h);
    let tau = map.params.radius_m as f32;
    for iy in 0..s.height {
        for ix in 0..s.width {
            let i = iy * s.width + ix;
            let c = if map.blocked[i] != 0 {
                OBSTACLE
            } else if map.floor[i] == 0 {
                NO_FLOOR
            } else if map.walkable[i] == 0 {
                TOO_CLOSE
            } else {
                let t = ((map.clearance[i] - tau) / 1.5).clamp(0.0, 1.0);
                let lerp = |a: f32, b: f32| (a + (b - a) * t) as u8;
                [lerp(110.0, 245.0), lerp(180.0, 250.0), lerp(110.0, 245.0)]
            };
            let py = (s.height - 1 - iy) as u32 * k;
            for dy in 0..k {
                for dx in 0..k {
                    img.put_pixel(ix as u32 * k + dx, py + dy, Rgb(c));
                }
            }
        }
    }
    let to_px =
        |x: f64, y: f64| -> (f64, f64) { ((x - s.origin[0]) / s.cell * k as f64, h as f64 - (y - s.origin[1]) / s.cell * k as f64) };
    let mut put = |img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]| {
        if x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h {
            img.put_pixel(x as u32, y as u32, Rgb(c));
        }
    };
    // Removed Gaussians are drawn where they would have mattered: over cells that are not obstacles anyway.
    for f in &map.floaters_xy {
        let over_obstacle = s.cell_of(f[0] as f64, f[1] as f64).is_some_and(|(ix, iy)| map.blocked[iy * s.width + ix] != 0);
        if over_obstacle {
            continue;
        }
        let (px, py) = to_px(f[0] as f64, f[1] as f64);
        put(&mut img, px as i64, py as i64, FLOATER);
    }
    let line = |img: &mut RgbImage, put: &mut Put, a: [f64; 2], b: [f64; 2], c: [u8; 3]| {
        let (pa, pb) = (to_px(a[0], a[1]), to_px(b[0], b[1]));
        let n = ((pb.0 - pa.0).hypot(pb.1 - pa.1).ceil() as usize).max(1);
        for t in 0..=n {
            let f = t as f64 / n as f64;
            put(img, (pa.0 + f * (pb.0 - pa.0)) as i64, (pa.1 + f * (pb.1 - pa.1)) as i64, c);
        }
    };
    for t in &map.surfaces {
        let (u, v) = (t.axis, [-t.axis[1], t.axis[0]]);
        let corner = |a: f64, b: f64| {
            [t.centre[0] + a * t.half[0] * u[0] + b * t.half[1] * v[0], t.centre[1] + a * t.half[0] * u[1] + b * t.half[1] * v[1]]
        };
        let corners = [corner(-1.0, -1.0), corner(1.0, -1.0), corner(1.0, 1.0), corner(-1.0, 1.0)];
        for k in 0..4 {
            line(&mut img, &mut put, corners[k], corners[(k + 1) % 4], SURFACE);
        }
    }
    for s in &map.seats {
        let (px, py) = to_px(s.point[0], s.point[1]);
        disc(&mut img, &mut put, px, py, (0.08 / map.spec.cell * k as f64).max(2.0), SEAT);
        line(&mut img, &mut put, s.point, [s.point[0] + 0.3 * s.facing[0], s.point[1] + 0.3 * s.facing[1]], SEAT);
        let (ax, ay) = to_px(s.approach[0], s.approach[1]);
        disc(&mut img, &mut put, ax, ay, (k as f64).max(2.0) * 0.75, SEAT);
    }
    if let Some(points) = route {
        let r = (k as f64).max(2.0);
        for seg in points.windows(2) {
            let (a, b) = (to_px(seg[0][0], seg[0][1]), to_px(seg[1][0], seg[1][1]));
            let n = ((b.0 - a.0).hypot(b.1 - a.1).ceil() as usize).max(1);
            for t in 0..=n {
                let f = t as f64 / n as f64;
                let (x, y) = (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1));
                disc(&mut img, &mut put, x, y, r * 0.5, ROUTE);
            }
        }
        if let (Some(first), Some(last)) = (points.first(), points.last()) {
            let (sx, sy) = to_px(first[0], first[1]);
            let (gx, gy) = to_px(last[0], last[1]);
            disc(&mut img, &mut put, sx, sy, r * 2.0, [20, 170, 40]);
            disc(&mut img, &mut put, gx, gy, r * 2.0, [220, 30, 30]);
        }
    }
    img
}

fn disc(img: &mut RgbImage, put: &mut impl FnMut(&mut RgbImage, i64, i64, [u8; 3]), x: f64, y: f64, r: f64, c: [u8; 3]) {
    let ri = r.ceil() as i64;
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            if ((dx * dx + dy * dy) as f64) <= r * r {
                put(img, x as i64 + dx, y as i64 + dy, c);
            }
        }
    }
}

/// Draw and save a PNG atomically.
pub fn write_png(map: &NavMap, route: Option<&[[f64; 2]]>, path: &Path) -> Result<(), NavError> {
    let img = draw(map, route);
    let err = |e: String| NavError::File { path: path.into(), why: e };
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).map_err(|e| err(e.to_string()))?;
    gs_core::write_atomically(path, |w| std::io::Write::write_all(w, &bytes)).map_err(NavError::Write)
}
