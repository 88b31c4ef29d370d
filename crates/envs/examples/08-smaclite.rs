//! Chapter 8 of the docs, runnable: SMAC-lite's maps, scripted battles, throughput, and the
//! ORCA figure of the chapter.
//!
//! ```text
//! cargo run --release --example 08-smaclite -p ovi-envs
//! cargo run --release --example 08-smaclite -p ovi-envs -- --figure docs/figures/08-orca.svg
//! ```
//!
//! 1. Every map's sizes (they equal SMAC's) and the raw reward of a perfect win.
//! 2. Random and focus-fire play on each map: win rate and mean return (SMAC-lite).
//! 3. Throughput: environment steps per second with each policy (use `--release`).
//! 4. With `--figure PATH`: draws one ORCA constraint in velocity space as an SVG.

use std::fmt::Write as _;
use std::time::Instant;

use ovi_envs::smaclite::orca::{self, Body, OrcaParams, OrcaScratch};
use ovi_envs::smaclite::{FocusFirePolicy, SmacliteConfig, Vec2, MAP_NAMES};
use ovi_envs::{rollout, Env, Policy, RandomPolicy};

fn dims_table() {
    println!("== SMAC-lite maps (sizes as in SMAC) ==");
    println!(
        "{:<11} {:>8} {:>9} {:>7} {:>9} {:>5} {:>10}",
        "map", "n_agents", "n_actions", "obs_dim", "state_dim", "limit", "max_reward"
    );
    for name in MAP_NAMES {
        let env = SmacliteConfig::new(name).build().expect("a built-in map");
        let s = env.spec();
        println!(
            "{name:<11} {:>8} {:>9} {:>7} {:>9} {:>5} {:>10}",
            s.n_agents,
            s.n_actions,
            s.obs_dim,
            s.state_dim,
            s.episode_limit,
            env.dims().max_reward
        );
    }
    println!();
}

fn battles() {
    println!("== Scripted play, 100 episodes per map (SMAC-lite, not SMAC) ==");
    for name in MAP_NAMES {
        let mut env = SmacliteConfig::new(name).build().expect("a built-in map");
        let random = rollout(&mut env, &mut RandomPolicy::new(1), 100, 0).expect("valid actions");
        let mut focus = FocusFirePolicy::new(env.map());
        let focus = rollout(&mut env, &mut focus, 100, 0).expect("valid actions");
        println!(
            "{name:<11} random: won {:>5.1}%  return {:5.2}   focus-fire: won {:>5.1}%  return {:5.2}  length {:5.1}",
            100.0 * random.win_rate,
            random.return_mean,
            100.0 * focus.win_rate,
            focus.return_mean,
            focus.episode_length_mean
        );
    }
    println!();
}

/// Runs episodes of `policy` for at least `min_steps` steps; returns steps per second.
fn steps_per_second(env: &mut dyn Env, policy: &mut dyn Policy, min_steps: usize) -> f64 {
    let mut joint = vec![0; env.n_agents()];
    let (mut steps, mut seed) = (0usize, 0u64);
    let start = Instant::now();
    while steps < min_steps {
        env.reset(seed);
        seed += 1;
        loop {
            policy.act(env, &mut joint);
            steps += 1;
            if env.step(&joint).expect("valid actions").done() {
                break;
            }
        }
    }
    steps as f64 / start.elapsed().as_secs_f64()
}

fn throughput() {
    println!("== Throughput: env steps per second, one thread (policy time included) ==");
    for name in MAP_NAMES {
        let mut env = SmacliteConfig::new(name).build().expect("a built-in map");
        let random = steps_per_second(&mut env, &mut RandomPolicy::new(1), 200_000);
        let mut focus = FocusFirePolicy::new(env.map());
        let focus = steps_per_second(&mut env, &mut focus, 200_000);
        println!("{name:<11} random {random:>10.0}/s   focus-fire {focus:>10.0}/s");
    }
}

/// The truncated velocity obstacle `{v : ∃ t ∈ (0, τ], |v·t − p| < R}` shifted by `shift`,
/// as an SVG path: the near arc of the cut-off circle `p/τ, R/τ`, then the legs to `far`.
fn velocity_obstacle(
    p: Vec2,
    r: f64,
    tau: f64,
    shift: Vec2,
    far: f64,
    map: &dyn Fn(Vec2) -> (f64, f64),
) -> String {
    let c = p / tau;
    let rho = r / tau;
    let alpha = (rho / c.norm()).asin();
    let base = c.y.atan2(c.x);
    let leg_len = (c.norm_sq() - rho * rho).sqrt();
    let dir = |a: f64| Vec2::new(a.cos(), a.sin());
    let (left, right) = (dir(base + alpha), dir(base - alpha));
    let mut d = String::new();
    let pt = |v: Vec2| map(v + shift);
    let (x, y) = pt(right * leg_len);
    let _ = write!(d, "M {x:.1} {y:.1}");
    // Near arc of the cut-off circle, from the right tangent point to the left one.
    for k in 0..=32 {
        let a0 = (right * leg_len - c).y.atan2((right * leg_len - c).x);
        let a1 = (left * leg_len - c).y.atan2((left * leg_len - c).x);
        // Go the short way round, through the side facing the origin.
        let mut span = a1 - a0;
        if span > 0.0 {
            span -= 2.0 * std::f64::consts::PI;
        }
        let a = a0 + span * f64::from(k) / 32.0;
        let (x, y) = pt(c + dir(a) * rho);
        let _ = write!(d, " L {x:.1} {y:.1}");
    }
    let (x, y) = pt(left * far);
    let _ = write!(d, " L {x:.1} {y:.1}");
    let (x, y) = pt(right * far);
    let _ = write!(d, " L {x:.1} {y:.1} Z");
    d
}

fn figure(path: &str) {
    // A walks east at its preferred velocity; B, ahead and slightly north, walks west.
    let params = OrcaParams {
        time_horizon: 1.0,
        tps: 16.0,
    };
    let a = Body {
        pos: Vec2::new(0.0, 0.0),
        vel: Vec2::new(2.5, 0.0),
        radius: 0.5,
    };
    let b = Body {
        pos: Vec2::new(2.0, 0.6),
        vel: Vec2::new(-1.0, 0.0),
        radius: 0.5,
    };
    let speed = 3.15;
    let line = orca::unit_line(&a, &b, 0.5, &params).expect("not touching");
    let mut scratch = OrcaScratch::default();
    scratch.lines.push(line);
    let new_v = orca::solve(&mut scratch, 0, speed, a.vel);
    let rel = a.vel - b.vel;
    // u: from the relative velocity to the nearest point of the obstacle's boundary.
    let u = (line.point - a.vel) * 2.0;

    let (w, h, s) = (760.0, 500.0, 55.0);
    let (ox, oy) = (260.0, 280.0);
    let map = |v: Vec2| (ox + v.x * s, oy - v.y * s);
    let mut svg = String::new();
    let _ = writeln!(
        svg,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="14">
<rect width="{w}" height="{h}" fill="#ffffff"/>
<defs><marker id="arrow" viewBox="0 0 10 10" refX="9" refY="5" markerWidth="7" markerHeight="7" orient="auto-start-reverse"><path d="M 0 0 L 10 5 L 0 10 z" fill="context-stroke"/></marker></defs>
<text x="16" y="26" font-size="16">ORCA in A's velocity space (SMAC-lite, τ = 1 s): B moves, so A takes half of u</text>"##
    );
    // Forbidden half-plane of A: right of the line through q along d.
    let (q, d) = (line.point, line.direction);
    let n = Vec2::new(d.y, -d.x); // points into the forbidden side
    let corners = [
        q - d * 20.0,
        q + d * 20.0,
        q + d * 20.0 + n * 20.0,
        q - d * 20.0 + n * 20.0,
    ];
    let poly: Vec<String> = corners
        .iter()
        .map(|&c| {
            let (x, y) = map(c);
            format!("{x:.1},{y:.1}")
        })
        .collect();
    let _ = writeln!(
        svg,
        r##"<clipPath id="view"><rect x="0" y="40" width="{w}" height="{}"/></clipPath>
<g clip-path="url(#view)">
<polygon points="{}" fill="#d62728" fill-opacity="0.10"/>"##,
        h - 40.0,
        poly.join(" ")
    );
    // The velocity obstacle of A induced by B, in A's velocity space: vel_B + VO.
    let vo = velocity_obstacle(
        b.pos - a.pos,
        a.radius + b.radius,
        params.time_horizon,
        b.vel,
        12.0,
        &map,
    );
    let _ = writeln!(
        svg,
        r##"<path d="{vo}" fill="#7f7f7f" fill-opacity="0.25" stroke="#555" stroke-width="1.2"/>"##
    );
    let (x1, y1) = map(q - d * 20.0);
    let (x2, y2) = map(q + d * 20.0);
    let _ = writeln!(
        svg,
        r##"<line x1="{x1:.1}" y1="{y1:.1}" x2="{x2:.1}" y2="{y2:.1}" stroke="#d62728" stroke-width="2"/></g>"##
    );
    // Axes and the speed limit.
    let (cx, cy) = map(Vec2::ZERO);
    let _ = writeln!(
        svg,
        r##"<line x1="20" y1="{cy}" x2="{}" y2="{cy}" stroke="#bbb"/><line x1="{cx}" y1="50" x2="{cx}" y2="{}" stroke="#bbb"/>
<circle cx="{cx}" cy="{cy}" r="{:.1}" fill="none" stroke="#1f77b4" stroke-dasharray="5 4"/>"##,
        w - 20.0,
        h - 10.0,
        speed * s
    );
    let arrow = |svg: &mut String, from: Vec2, to: Vec2, colour: &str| {
        let (x1, y1) = map(from);
        let (x2, y2) = map(to);
        let _ = writeln!(
            svg,
            r##"<line x1="{x1:.1}" y1="{y1:.1}" x2="{x2:.1}" y2="{y2:.1}" stroke="{colour}" stroke-width="2" marker-end="url(#arrow)"/>"##
        );
    };
    arrow(&mut svg, Vec2::ZERO, a.vel, "#1f77b4");
    arrow(&mut svg, Vec2::ZERO, b.vel, "#ff7f0e");
    arrow(&mut svg, b.vel + rel, b.vel + rel + u, "#2ca02c");
    arrow(&mut svg, Vec2::ZERO, new_v, "#9467bd");
    let label = |svg: &mut String, at: Vec2, dx: f64, dy: f64, text: &str, colour: &str| {
        let (x, y) = map(at);
        let _ = writeln!(
            svg,
            r##"<text x="{:.1}" y="{:.1}" fill="{colour}">{text}</text>"##,
            x + dx,
            y + dy
        );
    };
    label(&mut svg, a.vel, 6.0, -8.0, "preferred v_A", "#1f77b4");
    label(&mut svg, b.vel, -40.0, 22.0, "v_B", "#ff7f0e");
    label(&mut svg, b.vel + rel + u * 0.5, 8.0, 16.0, "u", "#2ca02c");
    label(&mut svg, new_v, -70.0, 34.0, "new v_A (LP)", "#9467bd");
    label(
        &mut svg,
        b.vel + (b.pos - a.pos) * 1.6,
        0.0,
        0.0,
        "VO of A due to B",
        "#444",
    );
    label(
        &mut svg,
        q + d * 3.6,
        -20.0,
        -12.0,
        "ORCA line through v_A + u/2",
        "#d62728",
    );
    label(
        &mut svg,
        Vec2::new(-speed * 0.5, -speed * 0.866),
        -140.0,
        0.0,
        "speed limit |v| ≤ s",
        "#1f77b4",
    );
    let _ = writeln!(
        svg,
        r##"<text x="16" y="{}" fill="#444">grey: velocities of A that hit B within τ, given v_B; red side: forbidden for A. Units: cells/s.</text>"##,
        h - 14.0
    );
    svg.push_str("</svg>\n");
    std::fs::write(path, svg).expect("cannot write the figure");
    println!(
        "wrote {path}: preferred v_A = ({:.2}, {:.2}), new v_A = ({:.3}, {:.3})",
        a.vel.x, a.vel.y, new_v.x, new_v.y
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(k) = args.iter().position(|a| a == "--figure") {
        let path = args.get(k + 1).expect("--figure needs a path");
        figure(path);
        return;
    }
    dims_table();
    battles();
    throughput();
}
