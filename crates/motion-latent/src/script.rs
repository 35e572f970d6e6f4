//! Motion scripts (`script.toml`): what a human does in a scene, in order, and their resolution against a navmap
//! into a [`Plan`] — every point checked, every route planned — before any motion is synthesised.
//!
//! ```toml
//! frame = "nav"            # optional: "nav" (default) or "scene" (points in the scene file's own frame)
//!
//! [start]
//! at = "door"              # a point [x, y] (nav metres), an anchor, "seat:N" or "surface:N"
//! facing = [0.0, 1.0]      # optional; default: toward the first walk
//!
//! [anchors]                # optional named points, [x, y] or [x, y, z]
//! door = [0.4, -2.3]
//! cup = [1.2, 0.4, 0.80]
//!
//! [[action]]
//! walk = "seat:0"          # a point, an anchor, a seat (its approach) or a surface (its approach)
//! [[action]]
//! sit = "seat:0"           # a found seat, or { at = [x, y], facing = [dx, dy], height = 0.45 }
//! [[action]]
//! stay = 3.0               # seconds, seated or standing
//! [[action]]
//! stand = true
//! [[action]]
//! reach = "cup"            # a 3D point or anchor; hand = "left" | "right" (default right)
//! hand = "right"
//! [[action]]
//! turn = [1.0, 0.0]        # face a direction
//! [[action]]
//! idle = 2.0               # stand still, seconds
//! [[action]]
//! stop = true              # come to a halt
//! ```
//!
//! Each `[[action]]` names exactly one verb. Points are in the nav frame (metres, z up, floor at z = 0), or with
//! `frame = "scene"` in the scene file's frame, turned into the nav frame by the navmap's `scene_to_nav` when the
//! script is planned: `[x, y, z]` points exactly, `[x, y]` points as `[x, y, 0]` (exact for a z-up scene with its
//! floor at z = 0, such as the generated rooms), directions by its rotation; seat heights stay metres above the
//! floor. A `sit`
//! farther than 0.3 m from where the body stands walks to the seat's approach first; a `reach` farther than 0.5 m
//! (horizontally) steps to the walkable point nearest the reach point; walking while seated is an error that asks for `stand`. Every
//! error says which action and why: points off the map or not walkable (with the nearest walkable point), goals in
//! another walkable region, seats or surfaces the navmap does not have, reach points no hand can reach.

use std::collections::BTreeMap;
use std::path::Path;

use navmap::{NavError, NavMap, RouteOptions};

use crate::error::{MotionError, Result};

/// Which hand reaches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Hand {
    Left,
    Right,
}

/// A point as the script writes it.
#[derive(Clone, Debug, PartialEq)]
pub enum Target {
    Point(Vec<f64>),
    Anchor(String),
    Seat(usize),
    Surface(usize),
}

/// A seat as the script writes it: one found by the navmap, or given.
#[derive(Clone, Debug, PartialEq)]
pub enum SeatRef {
    Found(usize),
    Given { at: [f64; 2], facing: [f64; 2], height: f64 },
}

/// One action of a script.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    Walk { to: Target },
    Sit { seat: SeatRef },
    Stay { seconds: f64 },
    Stand,
    Reach { at: Target, hand: Hand },
    Turn { facing: [f64; 2] },
    Idle { seconds: f64 },
    Stop,
}

impl Action {
    pub fn verb(&self) -> &'static str {
        match self {
            Action::Walk { .. } => "walk",
            Action::Sit { .. } => "sit",
            Action::Stay { .. } => "stay",
            Action::Stand => "stand",
            Action::Reach { .. } => "reach",
            Action::Turn { .. } => "turn",
            Action::Idle { .. } => "idle",
            Action::Stop => "stop",
        }
    }
}

/// The frame a script's points are written in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Frame {
    Nav,
    Scene,
}

/// A parsed script.
#[derive(Clone, Debug, PartialEq)]
pub struct Script {
    pub frame: Frame,
    pub start: Target,
    pub start_facing: Option<[f64; 2]>,
    pub anchors: BTreeMap<String, Vec<f64>>,
    pub actions: Vec<Action>,
}

/// At most this many actions, and this many seconds of staying and idling in all.
pub const MAX_ACTIONS: usize = 200;
pub const MAX_SECONDS: f64 = 600.0;

const VERBS: [&str; 8] = ["walk", "sit", "stay", "stand", "reach", "turn", "idle", "stop"];

fn bad(why: impl std::fmt::Display) -> MotionError {
    MotionError::Invalid(why.to_string())
}

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

fn numbers(v: &toml::Value, what: &str, lens: &[usize]) -> Result<Vec<f64>> {
    let arr = v.as_array().ok_or_else(|| bad(format!("{what} must be an array of numbers, not {v}")))?;
    let xs: Option<Vec<f64>> = arr.iter().map(number).collect();
    let xs = xs.ok_or_else(|| bad(format!("{what} must hold numbers only, not {v}")))?;
    if !lens.contains(&xs.len()) {
        return Err(bad(format!(
            "{what} must have {} numbers, not {}",
            lens.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(" or "),
            xs.len()
        )));
    }
    if xs.iter().any(|x| !x.is_finite()) {
        return Err(bad(format!("{what} holds a number that is not finite: {v}")));
    }
    Ok(xs)
}

fn direction(v: &toml::Value, what: &str) -> Result<[f64; 2]> {
    let d = numbers(v, what, &[2])?;
    let n = d[0].hypot(d[1]);
    if n < 1e-9 {
        return Err(bad(format!("{what} must be a direction, not a zero vector")));
    }
    Ok([d[0] / n, d[1] / n])
}

fn indexed(s: &str, prefix: &str) -> Option<Result<usize>> {
    let rest = s.strip_prefix(prefix)?;
    Some(rest.parse::<usize>().map_err(|_| bad(format!("`{s}`: after `{prefix}` an index 0, 1, ... is needed"))))
}

fn target(v: &toml::Value, what: &str, lens: &[usize]) -> Result<Target> {
    match v {
        toml::Value::String(s) => {
            if let Some(k) = indexed(s, "seat:") {
                return Ok(Target::Seat(k?));
            }
            if let Some(k) = indexed(s, "surface:") {
                return Ok(Target::Surface(k?));
            }
            Ok(Target::Anchor(s.clone()))
        }
        toml::Value::Array(_) => Ok(Target::Point(numbers(v, what, lens)?)),
        other => Err(bad(format!("{what} must be a point [x, y], an anchor name, \"seat:N\" or \"surface:N\", not {other}"))),
    }
}

fn seconds(v: &toml::Value, what: &str) -> Result<f64> {
    let s = number(v).ok_or_else(|| bad(format!("{what} must be a number of seconds, not {v}")))?;
    if !(s.is_finite() && s > 0.0 && s <= MAX_SECONDS) {
        return Err(bad(format!("{what} must be between 0 and {MAX_SECONDS} seconds, not {s}")));
    }
    Ok(s)
}

fn action(k: usize, t: &toml::Table) -> Result<Action> {
    let verbs: Vec<&str> = VERBS.iter().copied().filter(|v| t.contains_key(*v)).collect();
    let name = match verbs.as_slice() {
        [one] => *one,
        [] => return Err(bad(format!("action {k} names no verb; use one of {}", VERBS.join(", ")))),
        many => return Err(bad(format!("action {k} names {} verbs ({}); one per [[action]]", many.len(), many.join(", ")))),
    };
    let allowed: &[&str] = match name {
        "reach" => &["reach", "hand"],
        _ => &[name],
    };
    if let Some(extra) = t.keys().find(|key| !allowed.contains(&key.as_str())) {
        return Err(bad(format!("action {k} ({name}): unknown key `{extra}`")));
    }
    let v = &t[name];
    let what = format!("action {k} ({name})");
    let yes = |v: &toml::Value| match v {
        toml::Value::Boolean(true) => Ok(()),
        other => Err(bad(format!("{what}: write `{name} = true`, not {other}"))),
    };
    Ok(match name {
        "walk" => Action::Walk { to: target(v, &what, &[2, 3])? },
        "sit" => match v {
            toml::Value::Table(s) => {
                if let Some(extra) = s.keys().find(|key| !["at", "facing", "height"].contains(&key.as_str())) {
                    return Err(bad(format!("{what}: unknown key `{extra}` (a seat is {{ at, facing, height }})")));
                }
                let get = |key: &str| s.get(key).ok_or_else(|| bad(format!("{what}: a given seat needs `{key}`")));
                let at = numbers(get("at")?, &format!("{what} at"), &[2])?;
                let facing = direction(get("facing")?, &format!("{what} facing"))?;
                let height = number(get("height")?).ok_or_else(|| bad(format!("{what}: height must be a number")))?;
                if !(0.2..=0.9).contains(&height) {
                    return Err(bad(format!("{what}: a seat {height} m high cannot be sat on (0.2-0.9 m)")));
                }
                Action::Sit { seat: SeatRef::Given { at: [at[0], at[1]], facing, height } }
            }
            _ => match target(v, &what, &[2])? {
                Target::Seat(i) => Action::Sit { seat: SeatRef::Found(i) },
                _ => return Err(bad(format!("{what}: sit on \"seat:N\" or on {{ at = [x, y], facing = [dx, dy], height = h }}"))),
            },
        },
        "stay" => Action::Stay { seconds: seconds(v, &what)? },
        "idle" => Action::Idle { seconds: seconds(v, &what)? },
        "stand" => {
            yes(v)?;
            Action::Stand
        }
        "stop" => {
            yes(v)?;
            Action::Stop
        }
        "turn" => Action::Turn { facing: direction(v, &what)? },
        "reach" => {
            let hand = match t.get("hand").map(|h| h.as_str()) {
                None | Some(Some("right")) => Hand::Right,
                Some(Some("left")) => Hand::Left,
                Some(_) => return Err(bad(format!("{what}: hand must be \"left\" or \"right\""))),
            };
            let at = target(v, &what, &[3])?;
            if matches!(at, Target::Seat(_)) {
                return Err(bad(format!("{what}: reach for a 3D point or a surface, not a seat")));
            }
            Action::Reach { at, hand }
        }
        _ => unreachable!("VERBS lists every verb"),
    })
}

impl Script {
    /// Parse a script's text (see the module notes).
    pub fn parse(text: &str) -> Result<Script> {
        let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| bad(format!("not valid TOML: {}", e.message())))?;
        if let Some(extra) = doc.keys().find(|k| !["frame", "start", "anchors", "action"].contains(&k.as_str())) {
            return Err(bad(format!("unknown section `{extra}` (a script has frame, [start], [anchors] and [[action]])")));
        }
        let frame = match doc.get("frame").map(|f| f.as_str()) {
            None | Some(Some("nav")) => Frame::Nav,
            Some(Some("scene")) => Frame::Scene,
            Some(_) => return Err(bad("frame must be \"nav\" or \"scene\"")),
        };
        let start = doc.get("start").and_then(|s| s.as_table()).ok_or_else(|| bad("the script needs a [start] with `at`"))?;
        if let Some(extra) = start.keys().find(|k| !["at", "facing"].contains(&k.as_str())) {
            return Err(bad(format!("[start]: unknown key `{extra}`")));
        }
        let at = start.get("at").ok_or_else(|| bad("[start] needs `at`"))?;
        let start_target = target(at, "[start] at", &[2, 3])?;
        let start_facing = start.get("facing").map(|f| direction(f, "[start] facing")).transpose()?;
        let mut anchors = BTreeMap::new();
        if let Some(a) = doc.get("anchors") {
            let a = a.as_table().ok_or_else(|| bad("[anchors] must be a table of name = [x, y] or [x, y, z]"))?;
            for (name, v) in a {
                if name.starts_with("seat:") || name.starts_with("surface:") {
                    return Err(bad(format!("anchor `{name}`: names starting with seat: or surface: are the navmap's")));
                }
                anchors.insert(name.clone(), numbers(v, &format!("anchor `{name}`"), &[2, 3])?);
            }
        }
        let list = match doc.get("action") {
            Some(toml::Value::Array(list)) => list,
            Some(_) => return Err(bad("actions are written as [[action]] tables")),
            None => return Err(bad("the script has no [[action]]")),
        };
        if list.is_empty() || list.len() > MAX_ACTIONS {
            return Err(bad(format!("a script holds 1 to {MAX_ACTIONS} actions, not {}", list.len())));
        }
        let actions = list
            .iter()
            .enumerate()
            .map(|(k, v)| v.as_table().ok_or_else(|| bad(format!("action {k} must be a table"))).and_then(|t| action(k, t)))
            .collect::<Result<Vec<_>>>()?;
        let total: f64 =
            actions.iter().map(|a| if let Action::Stay { seconds } | Action::Idle { seconds } = a { *seconds } else { 0.0 }).sum();
        if total > MAX_SECONDS {
            return Err(bad(format!("the script stays and idles {total:.0} s in all; at most {MAX_SECONDS} s")));
        }
        Ok(Script { frame, start: start_target, start_facing, anchors, actions })
    }

    /// Read and parse the script at `path`; errors name the file.
    pub fn read(path: &Path) -> Result<Script> {
        let text = std::fs::read_to_string(path).map_err(|e| MotionError::file(path, e))?;
        Script::parse(&text).map_err(|e| e.in_file(path))
    }
}

/// One resolved step of a [`Plan`].
#[derive(Clone, Debug, PartialEq)]
pub enum Step {
    /// Walk the route (nav xy waypoints, from the current position to the goal).
    Walk {
        route: Vec<[f64; 2]>,
        length_m: f64,
    },
    /// Sit down on the seat: its point, height and facing; the body stands at `from` (the approach) before.
    Sit {
        point: [f64; 2],
        height: f64,
        facing: [f64; 2],
        from: [f64; 2],
    },
    /// Hold the current posture.
    Stay {
        seconds: f64,
    },
    /// Stand up from the seat, ending at `to` (the approach).
    Stand {
        to: [f64; 2],
    },
    /// Reach `point` (nav, z up) with `hand`, standing at `from`.
    Reach {
        point: [f64; 3],
        hand: Hand,
        from: [f64; 2],
    },
    Turn {
        facing: [f64; 2],
    },
    Idle {
        seconds: f64,
    },
    Stop,
}

/// A script resolved against a navmap: where the body starts and each step, with the index of the script action
/// each step comes from (a `sit` far from its seat gives a walk and a sit).
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub start: [f64; 2],
    pub facing: [f64; 2],
    pub steps: Vec<(usize, Step)>,
    /// The options the routes were planned with (a walk planned again while it is rolled out uses them too).
    pub route_options: RouteOptions,
}

/// How far the body may stand from where an action needs it before a walk is put in.
pub const NEAR_M: f64 = 0.3;
/// How far a hand reaches horizontally from where the body stands, and the heights it reaches.
pub const REACH_M: f64 = 0.75;
/// A reach from where the body stands when its point is this near (horizontally); else the body steps first to the
/// walkable point nearest the reach point, when that is more than [`STEP_M`] away. The default model's hand, held by
/// the reach's posture term, reaches table tops about 0.5 m from the pelvis; farther ones it missed by 0.2-0.3 m.
pub const REACH_STAND_M: f64 = 0.5;
pub const STEP_M: f64 = 0.1;
pub const REACH_HEIGHTS: [f64; 2] = [0.2, 1.9];

fn nav_error(k: Option<usize>, verb: &str, e: NavError) -> MotionError {
    match k {
        Some(k) => bad(format!("action {k} ({verb}): {e}")),
        None => bad(format!("[start]: {e}")),
    }
}

impl Script {
    /// A script point to nav `[x, y, z?]`.
    fn point(&self, t: &Target, map: &NavMap, k: Option<usize>, verb: &str) -> Result<Vec<f64>> {
        let place = || k.map_or("[start]".to_string(), |k| format!("action {k} ({verb})"));
        match t {
            Target::Point(p) => Ok(p.clone()),
            Target::Anchor(name) => self.anchors.get(name).cloned().ok_or_else(|| {
                let known: Vec<&str> = self.anchors.keys().map(String::as_str).collect();
                bad(format!(
                    "{}: no anchor `{name}` (anchors: {})",
                    place(),
                    if known.is_empty() { "none".into() } else { known.join(", ") }
                ))
            }),
            Target::Seat(i) => map.seats.get(*i).map(|s| s.approach.to_vec()).ok_or_else(|| {
                bad(format!("{}: seat:{i} was not found; the navmap has {} seats{}", place(), map.seats.len(), seat_hint(map)))
            }),
            Target::Surface(i) => {
                let s = map.surfaces.get(*i).ok_or_else(|| {
                    bad(format!("{}: surface:{i} was not found; the navmap has {} surfaces", place(), map.surfaces.len()))
                })?;
                Ok(vec![s.centre[0], s.centre[1], s.height])
            }
        }
    }

    /// Where the body stands for a script point (nav xy): the point itself, or a seat's or a surface's approach.
    fn stand_at(&self, t: &Target, map: &NavMap, k: Option<usize>, verb: &str) -> Result<[f64; 2]> {
        let p = self.point(t, map, k, verb)?;
        Ok(match t {
            Target::Surface(i) => map.surfaces[*i].approach,
            _ => [p[0], p[1]],
        })
    }

    /// The script with its points in the nav frame of `map` (itself when it is written in the nav frame).
    pub fn in_nav_frame(&self, map: &NavMap) -> Script {
        if self.frame == Frame::Nav {
            return self.clone();
        }
        let t = &map.scene_to_nav;
        let point = |p: &[f64]| -> Vec<f64> {
            let q = t.apply_point(glam::DVec3::new(p[0], p[1], p.get(2).copied().unwrap_or(0.0)));
            if p.len() == 2 { vec![q.x, q.y] } else { vec![q.x, q.y, q.z] }
        };
        let dir = |d: [f64; 2]| -> [f64; 2] {
            let q = t.rotation * glam::DVec3::new(d[0], d[1], 0.0);
            let n = q.x.hypot(q.y).max(1e-12);
            [q.x / n, q.y / n]
        };
        let target = |x: &Target| match x {
            Target::Point(p) => Target::Point(point(p)),
            other => other.clone(),
        };
        let actions = self
            .actions
            .iter()
            .map(|a| match a {
                Action::Walk { to } => Action::Walk { to: target(to) },
                Action::Sit { seat: SeatRef::Given { at, facing, height } } => {
                    let p = point(at);
                    Action::Sit { seat: SeatRef::Given { at: [p[0], p[1]], facing: dir(*facing), height: *height } }
                }
                Action::Reach { at, hand } => Action::Reach { at: target(at), hand: *hand },
                Action::Turn { facing } => Action::Turn { facing: dir(*facing) },
                other => other.clone(),
            })
            .collect();
        Script {
            frame: Frame::Nav,
            start: target(&self.start),
            start_facing: self.start_facing.map(dir),
            anchors: self.anchors.iter().map(|(k, v)| (k.clone(), point(v))).collect(),
            actions,
        }
    }

    /// Resolve the script against `map` (see the module notes): every point checked and every route planned.
    pub fn plan(&self, map: &NavMap, opts: &RouteOptions) -> Result<Plan> {
        if self.frame == Frame::Scene {
            return self.in_nav_frame(map).plan(map, opts);
        }
        let start = self.stand_at(&self.start, map, None, "")?;
        map.route(start, start, opts).map_err(|e| nav_error(None, "", e))?;
        let mut at = start;
        let mut seated: Option<[f64; 2]> = None;
        let mut steps: Vec<(usize, Step)> = Vec::new();
        let walk = |k: usize, verb: &str, from: [f64; 2], to: [f64; 2], steps: &mut Vec<(usize, Step)>| -> Result<()> {
            let r = map.route(from, to, opts).map_err(|e| nav_error(Some(k), verb, e))?;
            steps.push((k, Step::Walk { route: r.waypoints, length_m: r.length_m }));
            Ok(())
        };
        for (k, a) in self.actions.iter().enumerate() {
            let verb = a.verb();
            let seated_error = || bad(format!("action {k} ({verb}): the body is seated; add `stand = true` before it"));
            match a {
                Action::Walk { to } => {
                    if seated.is_some() {
                        return Err(seated_error());
                    }
                    let goal = self.stand_at(to, map, Some(k), verb)?;
                    walk(k, verb, at, goal, &mut steps)?;
                    at = goal;
                }
                Action::Sit { seat } => {
                    if seated.is_some() {
                        return Err(seated_error());
                    }
                    let (point, height, facing, from) = match seat {
                        SeatRef::Found(i) => {
                            let s = map.seats.get(*i).ok_or_else(|| {
                                bad(format!(
                                    "action {k} (sit): seat:{i} was not found; the navmap has {} seats{}",
                                    map.seats.len(),
                                    seat_hint(map)
                                ))
                            })?;
                            (s.point, s.height, s.facing, s.approach)
                        }
                        SeatRef::Given { at: point, facing, height } => {
                            let front = [point[0] + 0.45 * facing[0], point[1] + 0.45 * facing[1]];
                            let from = map.nearest_walkable_within(front, 0.8).ok_or_else(|| {
                                bad(format!(
                                    "action {k} (sit): nowhere walkable within 0.8 m in front of the seat at ({:.2}, {:.2})",
                                    point[0], point[1]
                                ))
                            })?;
                            (*point, *height, *facing, from)
                        }
                    };
                    if dist(at, from) > NEAR_M {
                        walk(k, verb, at, from, &mut steps)?;
                    }
                    steps.push((k, Step::Sit { point, height, facing, from }));
                    seated = Some(from);
                    at = point;
                }
                Action::Stay { seconds } => steps.push((k, Step::Stay { seconds: *seconds })),
                Action::Stand => {
                    let Some(to) = seated.take() else {
                        return Err(bad(format!("action {k} (stand): the body is not seated")));
                    };
                    steps.push((k, Step::Stand { to }));
                    at = to;
                }
                Action::Reach { at: target, hand } => {
                    if seated.is_some() {
                        return Err(seated_error());
                    }
                    let p = self.point(target, map, Some(k), verb)?;
                    let point = match target {
                        // The point of the top nearest its approach, 10 cm in from the edge.
                        Target::Surface(i) => surface_point_near(&map.surfaces[*i], map.surfaces[*i].approach, 0.1),
                        _ => [p[0], p[1], p.get(2).copied().unwrap_or(0.0)],
                    };
                    if !(REACH_HEIGHTS[0]..=REACH_HEIGHTS[1]).contains(&point[2]) {
                        return Err(bad(format!(
                            "action {k} (reach): ({:.2}, {:.2}, {:.2}) is {:.2} m high; a standing hand reaches {:.1}-{:.1} m",
                            point[0], point[1], point[2], point[2], REACH_HEIGHTS[0], REACH_HEIGHTS[1]
                        )));
                    }
                    let nearest = map.nearest_walkable_within([point[0], point[1]], REACH_M).ok_or_else(|| {
                        bad(format!(
                            "action {k} (reach): ({:.2}, {:.2}, {:.2}) is farther than {REACH_M} m from anywhere walkable",
                            point[0], point[1], point[2]
                        ))
                    })?;
                    // Reach from here when the point is near enough; else step to the walkable point nearest it.
                    let here = dist(at, [point[0], point[1]]) <= REACH_STAND_M && map.is_walkable(at[0], at[1]);
                    let from = if here { at } else { nearest };
                    if dist(at, from) > STEP_M {
                        walk(k, verb, at, from, &mut steps)?;
                        at = from;
                    }
                    steps.push((k, Step::Reach { point, hand: *hand, from }));
                }
                Action::Turn { facing } => steps.push((k, Step::Turn { facing: *facing })),
                Action::Idle { seconds } => {
                    if seated.is_some() {
                        return Err(seated_error());
                    }
                    steps.push((k, Step::Idle { seconds: *seconds }));
                }
                Action::Stop => steps.push((k, Step::Stop)),
            }
        }
        let facing = self.start_facing.unwrap_or_else(|| {
            let first = steps.iter().find_map(|(_, s)| match s {
                Step::Walk { route, .. } => route.get(1).copied(),
                _ => None,
            });
            match first {
                Some(q) if dist(q, start) > 1e-6 => {
                    let d = dist(q, start);
                    [(q[0] - start[0]) / d, (q[1] - start[1]) / d]
                }
                _ => [0.0, 1.0],
            }
        });
        Ok(Plan { start, facing, steps, route_options: *opts })
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn seat_hint(map: &NavMap) -> String {
    if map.seats.is_empty() {
        " (none were found: `aha navmap` prints why, or give the seat as { at, facing, height })".into()
    } else {
        String::new()
    }
}

/// The point of surface `t`'s top nearest `p`, `inset` metres in from its edge, at the top's height.
pub fn surface_point_near(t: &navmap::Surface, p: [f64; 2], inset: f64) -> [f64; 3] {
    let (u, v) = (t.axis, [-t.axis[1], t.axis[0]]);
    let d = [p[0] - t.centre[0], p[1] - t.centre[1]];
    let a = (d[0] * u[0] + d[1] * u[1]).clamp(-(t.half[0] - inset).max(0.0), (t.half[0] - inset).max(0.0));
    let b = (d[0] * v[0] + d[1] * v[1]).clamp(-(t.half[1] - inset).max(0.0), (t.half[1] - inset).max(0.0));
    [t.centre[0] + a * u[0] + b * v[0], t.centre[1] + a * u[1] + b * v[1], t.height]
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;
    use gs_core::procedural::{SeatKind, furnished_room};

    fn room(seed: u64) -> (NavMap, gs_core::procedural::FurnishedTruth) {
        let (cloud, truth) = furnished_room(seed);
        (navmap::build(&cloud, &navmap::NavParams::default()).unwrap(), truth)
    }

    fn nav(map: &NavMap, p: [f64; 3]) -> [f64; 3] {
        map.scene_to_nav.apply_point(DVec3::from_array(p)).to_array()
    }

    fn err(text: &str) -> String {
        Script::parse(text).unwrap_err().to_string()
    }

    #[test]
    fn the_issue_script_resolves_to_routes_and_action_points() {
        let (map, truth) = room(5);
        let out = nav(&map, [truth.outside_door[0], truth.outside_door[1], 0.0]);
        let chair = truth.seats.iter().position(|s| s.kind == SeatKind::Chair).unwrap();
        // The found seat that is this chair.
        let c = nav(&map, [truth.seats[chair].point[0], truth.seats[chair].point[1], 0.0]);
        let seat = map.seats.iter().position(|s| (s.point[0] - c[0]).hypot(s.point[1] - c[1]) < 0.25).unwrap();
        let table = &truth.surfaces[0];
        let t = nav(&map, [(table.top[0] + table.top[1]) / 2.0, (table.top[2] + table.top[3]) / 2.0, table.top_z]);
        let text = format!(
            r#"
            [start]
            at = "outside"
            [anchors]
            outside = [{}, {}]
            [[action]]
            sit = "seat:{seat}"
            [[action]]
            stay = 3
            [[action]]
            stand = true
            [[action]]
            reach = "surface:0"
            hand = "left"
            [[action]]
            walk = "outside"
            "#,
            out[0], out[1]
        );
        let script = Script::parse(&text).unwrap();
        assert_eq!(script.actions.len(), 5);
        let plan = script.plan(&map, &RouteOptions::default()).unwrap();
        let verbs: Vec<(usize, &str)> = plan
            .steps
            .iter()
            .map(|(k, s)| {
                (
                    *k,
                    match s {
                        Step::Walk { .. } => "walk",
                        Step::Sit { .. } => "sit",
                        Step::Stay { .. } => "stay",
                        Step::Stand { .. } => "stand",
                        Step::Reach { .. } => "reach",
                        _ => "other",
                    },
                )
            })
            .collect();
        // The reach walks first only when the table is out of reach from the chair's approach.
        let with_walk = [(0, "walk"), (0, "sit"), (1, "stay"), (2, "stand"), (3, "walk"), (3, "reach"), (4, "walk")];
        assert!(verbs == with_walk || verbs == [with_walk[..4].to_vec(), with_walk[5..].to_vec()].concat(), "{plan:?}");
        let Step::Sit { point, height, .. } = plan.steps[1].1 else { unreachable!() };
        assert!((height - truth.seats[chair].seat_z).abs() < 0.02 && (point[0] - c[0]).hypot(point[1] - c[1]) < 0.25);
        let Some(Step::Reach { point, hand, from }) = plan.steps.iter().map(|s| s.1.clone()).find(|s| matches!(s, Step::Reach { .. }))
        else {
            unreachable!()
        };
        assert_eq!(hand, Hand::Left);
        assert!((point[2] - t[2]).abs() < 0.02 && dist([point[0], point[1]], from) <= REACH_M, "{point:?} from {from:?}");
        // Every walk starts where the last step left the body and stays on walkable cells.
        for (_, s) in &plan.steps {
            if let Step::Walk { route, .. } = s {
                assert!(route.windows(2).all(|w| map.segment_walkable(w[0], w[1])));
            }
        }
        assert!(dist(plan.start, [out[0], out[1]]) < 1e-9);
    }

    #[test]
    fn bad_scripts_say_which_action_and_why() {
        let head = "[start]\nat = [0.0, 0.0]\n";
        assert!(err("[start\n").contains("not valid TOML"));
        assert!(err("[[action]]\nwalk = [1, 2]\n").contains("needs a [start]"));
        assert!(err(head).contains("no [[action]]"));
        assert!(err(&format!("{head}[[action]]\nwalk = [1, 2]\nsit = \"seat:0\"\n")).contains("action 0 names 2 verbs"));
        assert!(err(&format!("{head}[[action]]\nwalk = [1, 2]\nspeed = 3\n")).contains("unknown key `speed`"));
        assert!(err(&format!("{head}[[action]]\nstay = -1\n")).contains("between 0 and"));
        assert!(err(&format!("{head}[[action]]\nsit = \"seat:x\"\n")).contains("an index"));
        assert!(err(&format!("{head}[[action]]\nturn = [0, 0]\n")).contains("zero vector"));
        assert!(err(&format!("{head}[[action]]\nreach = [1, 2]\n")).contains("3 numbers"));
        assert!(err(&format!("{head}[[action]]\nsit = {{ at = [1, 2], facing = [1, 0], height = 2.0 }}\n")).contains("cannot be sat on"));
        assert!(err(&format!("{head}[[action]]\nwalk = [nan, 1]\n")).contains("not finite"));
        assert!(err(&format!("frame = \"world\"\n{head}[[action]]\nstop = true\n")).contains("frame must be"));

        let (map, truth) = room(5);
        let inside = nav(&map, [truth.inside_door[0], truth.inside_door[1], 0.0]);
        let plan = |actions: &str| {
            let text = format!("[start]\nat = [{}, {}]\n{actions}", inside[0], inside[1]);
            Script::parse(&text).unwrap().plan(&map, &RouteOptions::default()).unwrap_err().to_string()
        };
        let e = plan("[[action]]\nsit = \"seat:40\"\n");
        assert!(e.contains("action 0 (sit): seat:40 was not found") && e.contains(&format!("{} seats", map.seats.len())), "{e}");
        let e = plan("[[action]]\nwalk = [100.0, 0.0]\n");
        assert!(e.contains("action 0 (walk)") && e.contains("outside the map"), "{e}");
        let t = nav(
            &map,
            [(truth.surfaces[0].top[0] + truth.surfaces[0].top[1]) / 2.0, (truth.surfaces[0].top[2] + truth.surfaces[0].top[3]) / 2.0, 0.0],
        );
        let e = plan(&format!("[[action]]\nwalk = [{}, {}]\n", t[0], t[1]));
        assert!(e.contains("is not walkable") && e.contains("nearest walkable point"), "{e}");
        let e = plan("[[action]]\nsit = \"seat:0\"\n[[action]]\nwalk = \"surface:0\"\n");
        assert!(e.contains("action 1 (walk): the body is seated"), "{e}");
        assert!(plan("[[action]]\nstand = true\n").contains("not seated"));
        assert!(plan("[[action]]\nwalk = \"kitchen\"\n").contains("no anchor `kitchen`"));
        let e = plan(&format!("[[action]]\nreach = [{}, {}, 2.5]\n", inside[0], inside[1]));
        assert!(e.contains("2.50 m high"), "{e}");
        let e = plan("[[action]]\nreach = [100.0, 0.0, 1.0]\n");
        assert!(e.contains("farther than"), "{e}");
    }
}
