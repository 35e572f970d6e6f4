//! The visit script of a generated furnished room (`gs_core::procedural::furnished_room`): in through the door, to
//! the sofa, sit, stay 2 s, stand, reach onto the table nearest the sofa — what `aha demo` does, and what
//! `aha scene furnished --script` writes for experiments over many layouts.
//!
//! Points are the generator's truth in the scene frame (metres, z up, floor at z = 0), and the script says so
//! (`frame = "scene"`): the navmap's nav frame is the scene's turned and shifted (its x axis and origin follow the
//! Gaussians' spread; for layout 0 a quarter turn and 0.3 m), so the planner turns them into nav coordinates. The sit goal is [`SIT_BEHIND_EDGE_M`] behind the seat's front
//! edge (a sitter does not sit in the middle of a deep sofa); the reach point is the table top's point nearest the
//! sofa, 10 cm in from the edge.

use gs_core::procedural::{FurnishedTruth, SeatKind};

/// Where a sitter's pelvis rests behind a seat's front edge (metres).
pub const SIT_BEHIND_EDGE_M: f64 = 0.2;

fn point(p: [f64; 2]) -> String {
    format!("[{:.3}, {:.3}]", p[0], p[1])
}

/// The first furnished layout of `tries` from seed `from` on that has a visit script (a sofa and a table; every
/// generated room has a table, most have a sofa), with its truth (`aha demo`'s room).
pub fn first_visitable(from: u64, tries: u64) -> Option<(u64, FurnishedTruth)> {
    (from..from.saturating_add(tries))
        .map(|seed| (seed, gs_core::procedural::furnished_room(seed).1))
        .find(|(_, t)| visit_script(t).is_some())
}

/// The visit script (`script.toml` text) of a room, or `None` when the room has no sofa with a facing or no table.
pub fn visit_script(t: &FurnishedTruth) -> Option<String> {
    let sofa = t.seats.iter().find(|s| s.kind == SeatKind::Sofa)?;
    let facing = sofa.facing?;
    let near = |top: [f64; 4], p: [f64; 2]| {
        let inset = 0.1;
        [p[0].clamp(top[0] + inset, top[1] - inset), p[1].clamp(top[2] + inset, top[3] - inset)]
    };
    let d = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    let table =
        t.surfaces.iter().min_by(|a, b| d(near(a.top, sofa.point), sofa.point).total_cmp(&d(near(b.top, sofa.point), sofa.point)))?;
    let reach = near(table.top, sofa.point);
    let front = sofa.front_depth()?;
    let back = (front - SIT_BEHIND_EDGE_M).max(0.0);
    let sit = [sofa.point[0] + back * facing[0], sofa.point[1] + back * facing[1]];
    Some(format!(
        "# In through the door, sit on the sofa, stand, reach onto the table (motion_latent::visit).\n\
         frame = \"scene\"\n\n[start]\nat = {}\nfacing = {}\n\n\
         [[action]]\nsit = {{ at = {}, facing = {}, height = {:.3} }}\n\n\
         [[action]]\nstay = 2\n\n[[action]]\nstand = true\n\n\
         [[action]]\nreach = [{:.3}, {:.3}, {:.3}]\nhand = \"right\"\n",
        point(t.inside_door),
        point(t.door_inward),
        point(sit),
        point(facing),
        sofa.seat_z,
        reach[0],
        reach[1],
        table.top_z
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::script::{Script, Step};
    use gs_core::procedural::furnished_room;

    #[test]
    fn a_visit_plans_in_the_room_it_was_written_for() {
        let (cloud, t) = (0..20).map(furnished_room).find(|(_, t)| visit_script(t).is_some()).unwrap();
        let map = navmap::build(&cloud, &navmap::NavParams::default()).unwrap();
        let plan = Script::parse(&visit_script(&t).unwrap()).unwrap().plan(&map, &navmap::RouteOptions::default()).unwrap();
        let sofa = t.seats.iter().find(|s| s.kind == SeatKind::Sofa).unwrap();
        // The sofa's top in the nav frame (the room is z-up, so the box stays axis-aligned up to a quarter turn).
        let corners: Vec<glam::DVec3> = [[sofa.top[0], sofa.top[2]], [sofa.top[1], sofa.top[3]]]
            .iter()
            .map(|c| map.scene_to_nav.apply_point(glam::DVec3::new(c[0], c[1], 0.0)))
            .collect();
        let top = [
            corners[0].x.min(corners[1].x),
            corners[0].x.max(corners[1].x),
            corners[0].y.min(corners[1].y),
            corners[0].y.max(corners[1].y),
        ];
        let Some(Step::Sit { point, height, .. }) = plan.steps.iter().map(|s| s.1.clone()).find(|s| matches!(s, Step::Sit { .. })) else {
            panic!("no sit in {plan:?}")
        };
        // On the sofa's top, nearer its front than its middle.
        assert!((height - sofa.seat_z).abs() < 1e-3);
        assert!(point[0] >= top[0] && point[0] <= top[1] && point[1] >= top[2] && point[1] <= top[3], "{point:?} outside {top:?}");
        // And the navmap found that seat there.
        assert!(map.seats.iter().any(|s| (s.point[0] - point[0]).hypot(s.point[1] - point[1]) < 0.5), "{:?}", map.seats);
        assert!(plan.steps.iter().any(|s| matches!(s.1, Step::Reach { .. })));
    }
}
