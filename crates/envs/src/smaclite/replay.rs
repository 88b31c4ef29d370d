//! Recording a SMAC-lite episode and drawing it: an animated SVG (SMIL `<animate>` on
//! positions, health and shields) or a self-contained HTML page with one inline SVG frame
//! per step and a slider. Used by `ovi render`.
//!
//! ```
//! use ovi_envs::smaclite::{replay::Replay, FocusFirePolicy, SmacliteConfig};
//!
//! let mut env = SmacliteConfig::new("3m").build().unwrap();
//! let mut policy = FocusFirePolicy::new(env.map());
//! let replay = Replay::record(&mut env, &mut policy, 0).unwrap();
//! assert!(replay.battle_won() && replay.steps() == 19);
//! let svg = replay.to_svg(0.25);
//! assert_eq!(svg.matches("<animateTransform").count(), 6); // one per unit
//! ```

use std::fmt::Write as _;

use super::{SmacLite, Team, Terrain, UnitType};
use crate::env::Env;
use crate::error::EnvError;
use crate::rollout::Policy;

/// Static facts about one unit.
#[derive(Clone, Debug)]
struct UnitInfo {
    team: Team,
    kind: UnitType,
    radius: f64,
    hp_max: f64,
    shield_max: f64,
}

/// One unit at the end of a step.
#[derive(Clone, Copy, Debug)]
struct UnitState {
    x: f64,
    y: f64,
    hp: f64,
    shield: f64,
    alive: bool,
}

/// The world after a step (frame 0: after reset), with the attacks fired during the step.
#[derive(Clone, Debug)]
struct Frame {
    units: Vec<UnitState>,
    shots: Vec<(usize, usize)>,
    ret: f64,
}

/// A recorded episode: the world after reset and after every step.
#[derive(Clone, Debug)]
pub struct Replay {
    /// The title drawn above the map (set it before drawing; see [`Replay::default_title`]).
    pub title: String,
    map: &'static str,
    terrain: Terrain,
    units: Vec<UnitInfo>,
    frames: Vec<Frame>,
    won: bool,
}

fn snapshot(env: &SmacLite, ret: f64) -> Frame {
    let world = env.world();
    Frame {
        units: world
            .units()
            .iter()
            .map(|u| UnitState {
                x: u.pos.x,
                y: u.pos.y,
                hp: u.hp,
                shield: u.shield,
                alive: u.alive(),
            })
            .collect(),
        shots: world
            .shots()
            .iter()
            .map(|s| (s.attacker, s.target))
            .collect(),
        ret,
    }
}

impl Replay {
    /// Plays one episode of `policy` on `env` (reset with `env_seed`) and records it.
    ///
    /// # Errors
    /// The [`EnvError`] of a step, if the policy picks an unavailable action.
    pub fn record(
        env: &mut SmacLite,
        policy: &mut dyn Policy,
        env_seed: u64,
    ) -> Result<Replay, EnvError> {
        env.reset(env_seed);
        let units = env
            .world()
            .units()
            .iter()
            .map(|u| UnitInfo {
                team: u.team,
                kind: u.kind,
                radius: u.radius(),
                hp_max: u.stats().hp,
                shield_max: u.stats().shield,
            })
            .collect();
        let mut frames = vec![snapshot(env, 0.0)];
        let mut joint = vec![0; env.n_agents()];
        let mut ret = 0.0;
        loop {
            policy.act(env, &mut joint);
            let out = env.step(&joint)?;
            ret += out.reward;
            frames.push(snapshot(env, ret));
            if out.done() {
                break;
            }
        }
        let mut replay = Replay {
            title: String::new(),
            map: env.map().name,
            terrain: env.map().terrain,
            units,
            frames,
            won: env.info().battle_won,
        };
        replay.title = replay.default_title("");
        Ok(replay)
    }

    /// Steps in the episode.
    #[must_use]
    pub fn steps(&self) -> usize {
        self.frames.len() - 1
    }

    /// Whether the agents won.
    #[must_use]
    pub fn battle_won(&self) -> bool {
        self.won
    }

    /// The episode's return.
    #[must_use]
    pub fn episode_return(&self) -> f64 {
        self.frames.last().map_or(0.0, |f| f.ret)
    }

    /// The map's name.
    #[must_use]
    pub fn map(&self) -> &'static str {
        self.map
    }

    /// `SMAC-lite <map> · <what> · won/lost after N steps · return R`.
    #[must_use]
    pub fn default_title(&self, what: &str) -> String {
        let what = if what.is_empty() {
            String::new()
        } else {
            format!(" · {what}")
        };
        format!(
            "SMAC-lite {}{what} · {} after {} steps · return {:.2}",
            self.map,
            if self.won { "won" } else { "lost" },
            self.steps(),
            self.episode_return()
        )
    }

    /// The replay as one SMIL-animated SVG document, `step_seconds` per step.
    ///
    /// # Panics
    /// If `step_seconds` is not a positive finite number.
    #[must_use]
    pub fn to_svg(&self, step_seconds: f64) -> String {
        check_step_seconds(step_seconds);
        animated_svg(self, step_seconds)
    }

    /// The replay as a self-contained HTML page with a slider and a play button.
    ///
    /// # Panics
    /// If `step_seconds` is not a positive finite number.
    #[must_use]
    pub fn to_html(&self, step_seconds: f64) -> String {
        check_step_seconds(step_seconds);
        html_page(self, step_seconds)
    }
}

fn check_step_seconds(step_seconds: f64) {
    assert!(
        step_seconds.is_finite() && step_seconds > 0.0,
        "Replay: step_seconds must be positive, found {step_seconds}"
    );
}

/// Pixels per map cell, height of the title band, side of the map in cells.
const SCALE: f64 = 20.0;
const TOP: f64 = 36.0;
const SIDE: f64 = 32.0;
const AGENT_COLOUR: &str = "#1f77b4";
const ENEMY_COLOUR: &str = "#d62728";

fn px(x: f64) -> f64 {
    x * SCALE
}

fn py(y: f64) -> f64 {
    TOP + (SIDE - y) * SCALE
}

/// The rows `[y_lo, y_hi]` shown: SIMPLE's corridor with a margin, or the whole map.
fn view(terrain: Terrain) -> (f64, f64) {
    match terrain {
        Terrain::Simple => (6.0, 26.0),
        Terrain::AllGreen => (0.0, SIDE),
    }
}

fn colour(team: Team) -> &'static str {
    match team {
        Team::Agent => AGENT_COLOUR,
        Team::Enemy => ENEMY_COLOUR,
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The opening tag, title and terrain shared by both formats. Drawing coordinates are
/// those of the whole map; the view box crops to [`view`].
fn svg_head(r: &Replay, out: &mut String) {
    let (y_lo, y_hi) = view(r.terrain);
    let top = py(y_hi) - TOP;
    let (w, h) = (px(SIDE), TOP + px(y_hi - y_lo) + 8.0);
    let _ = write!(
        out,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 {top} {w} {h}" font-family="sans-serif">
<rect y="{top}" width="{w}" height="{h}" fill="#fafafa"/>
<text x="8" y="{}" font-size="14">{}</text>
<rect x="0" y="{}" width="{w}" height="{}" fill="#efe9d9"/>
"##,
        top + 23.0,
        escape(&r.title),
        py(y_hi),
        px(y_hi - y_lo)
    );
    for o in r.terrain.obstacles() {
        // Clip to the view: the edge walls of SIMPLE lie just outside the map.
        let (x0, x1) = (o.x0.max(0.0), o.x1.min(SIDE));
        let (y0, y1) = (o.y0.max(y_lo), o.y1.min(y_hi));
        if x1 > x0 && y1 > y0 {
            let _ = writeln!(
                out,
                r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="#6b6b6b"/>"##,
                px(x0),
                py(y1),
                px(x1 - x0),
                px(y1 - y0)
            );
        }
    }
}

/// A unit drawn at the origin (to be translated): disc, type letter, health and shield bars.
/// `hp_bar` and `shield_bar` end the bars' `<rect` tags (their width, maybe animated).
fn unit_body(u: &UnitInfo, hp_bar: &str, shield_bar: &str, out: &mut String) {
    let r = px(u.radius);
    let letter = &u.kind.name()[..1];
    let _ = write!(
        out,
        r##"<circle r="{r:.1}" fill="{}" stroke="#111" stroke-width="1"/><text y="4" font-size="10" text-anchor="middle" fill="#fff">{letter}</text><rect x="{:.1}" y="{:.1}" width="{:.1}" height="3" fill="#444"/><rect x="{:.1}" y="{:.1}" height="3" fill="#2ca02c" {hp_bar}"##,
        colour(u.team),
        -r,
        -r - 6.0,
        2.0 * r,
        -r,
        -r - 6.0,
    );
    if u.shield_max > 0.0 {
        let _ = write!(
            out,
            r##"<rect x="{:.1}" y="{:.1}" height="2" fill="#17becf" {shield_bar}"##,
            -r,
            -r - 9.0
        );
    }
}

fn shot_line(r: &Replay, f: &Frame, (a, t): (usize, usize), extra: &str, out: &mut String) {
    let (p, q) = (f.units[a], f.units[t]);
    let _ = write!(
        out,
        r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{}" stroke-width="1.5" stroke-opacity="0.8" {extra}"#,
        px(p.x),
        py(p.y),
        px(q.x),
        py(q.y),
        colour(r.units[a].team)
    );
}

/// One SMIL-animated SVG: every attribute steps through the frames, linearly for motion and
/// bars, discretely for deaths and attack lines; the last frame is held for a second.
fn animated_svg(r: &Replay, step_seconds: f64) -> String {
    let n = r.frames.len();
    let hold = (1.0 / step_seconds).ceil() as usize;
    // Frame index of each key point; the last frame repeats to hold it.
    let keys: Vec<usize> = (0..n).chain(std::iter::repeat_n(n - 1, hold)).collect();
    let dur = (keys.len() - 1) as f64 * step_seconds;
    let key_times = keys
        .iter()
        .enumerate()
        .map(|(k, _)| format!("{:.5}", k as f64 / (keys.len() - 1) as f64))
        .collect::<Vec<_>>()
        .join(";");
    let series = |f: &dyn Fn(&Frame) -> String| -> String {
        keys.iter()
            .map(|&k| f(&r.frames[k]))
            .collect::<Vec<_>>()
            .join(";")
    };
    let mut out = String::new();
    svg_head(r, &mut out);
    for (i, u) in r.units.iter().enumerate() {
        let first = r.frames[0].units[i];
        let moves = series(&|f| format!("{:.1} {:.1}", px(f.units[i].x), py(f.units[i].y)));
        let alive = series(&|f| if f.units[i].alive { "1" } else { "0" }.to_string());
        let width = |frac: &dyn Fn(&UnitState) -> f64| {
            let vals = series(&|f| format!("{:.1}", 2.0 * px(u.radius) * frac(&f.units[i])));
            format!(
                r#"width="{:.1}"><animate attributeName="width" values="{vals}" dur="{dur:.2}s" repeatCount="indefinite"/></rect>"#,
                2.0 * px(u.radius) * frac(&first)
            )
        };
        let hp = width(&|s| s.hp / u.hp_max);
        let shield = width(&|s| {
            if u.shield_max > 0.0 {
                s.shield / u.shield_max
            } else {
                0.0
            }
        });
        let _ = write!(
            out,
            r#"<g transform="translate({:.1} {:.1})"><animateTransform attributeName="transform" type="translate" values="{moves}" dur="{dur:.2}s" repeatCount="indefinite"/><animate attributeName="opacity" values="{alive}" keyTimes="{key_times}" calcMode="discrete" dur="{dur:.2}s" repeatCount="indefinite"/>"#,
            px(first.x),
            py(first.y)
        );
        unit_body(u, &hp, &shield, &mut out);
        out.push_str("</g>\n");
    }
    let denom = (keys.len() - 1) as f64;
    for (k, f) in r.frames.iter().enumerate().skip(1) {
        let (a, b) = ((k - 1) as f64 / denom, k as f64 / denom);
        let anim = format!(
            r#"opacity="0"><animate attributeName="opacity" values="0;1;0" keyTimes="0;{a:.5};{b:.5}" calcMode="discrete" dur="{dur:.2}s" repeatCount="indefinite"/></line>"#
        );
        for &shot in &f.shots {
            shot_line(r, f, shot, &anim, &mut out);
            out.push('\n');
        }
    }
    let _ = writeln!(
        out,
        r##"<rect x="0" y="{:.1}" height="8" fill="#888" width="0"><animate attributeName="width" values="0;{:.1};{:.1}" keyTimes="0;{:.5};1" dur="{dur:.2}s" repeatCount="indefinite"/></rect>"##,
        py(view(r.terrain).0),
        px(SIDE),
        px(SIDE),
        (n - 1) as f64 / denom
    );
    out.push_str("</svg>\n");
    out
}

/// A self-contained HTML page: one inline SVG group per frame, a slider and a play button.
fn html_page(r: &Replay, step_seconds: f64) -> String {
    let mut svg = String::new();
    svg_head(r, &mut svg);
    for (k, f) in r.frames.iter().enumerate() {
        let _ = write!(
            svg,
            r#"<g class="frame" style="display:{}">"#,
            if k == 0 { "inline" } else { "none" }
        );
        for &shot in &f.shots {
            shot_line(r, f, shot, "/>", &mut svg);
        }
        for (i, u) in r.units.iter().enumerate() {
            let s = f.units[i];
            if !s.alive {
                continue;
            }
            let w = 2.0 * px(u.radius);
            let hp = format!(r#"width="{:.1}"/>"#, w * s.hp / u.hp_max);
            let shield = if u.shield_max > 0.0 {
                format!(r#"width="{:.1}"/>"#, w * s.shield / u.shield_max)
            } else {
                String::new()
            };
            let _ = write!(
                svg,
                r#"<g transform="translate({:.1} {:.1})">"#,
                px(s.x),
                py(s.y)
            );
            unit_body(u, &hp, &shield, &mut svg);
            svg.push_str("</g>");
        }
        svg.push_str("</g>\n");
    }
    svg.push_str("</svg>\n");
    let returns: Vec<String> = r.frames.iter().map(|f| format!("{:.3}", f.ret)).collect();
    format!(
        r#"<!doctype html>
<html><head><meta charset="utf-8"><title>{title}</title>
<style>body{{font-family:sans-serif;margin:16px}} #controls{{margin-top:8px}} input{{width:520px}}</style>
</head><body>
{svg}<div id="controls"><button id="play">play</button>
<input id="slider" type="range" min="0" max="{last}" value="0"> <span id="label"></span></div>
<script>
const frames = document.querySelectorAll("g.frame");
const returns = [{returns}];
const slider = document.getElementById("slider");
const label = document.getElementById("label");
let shown = 0, timer = null;
function show(k) {{
  frames[shown].style.display = "none";
  frames[k].style.display = "inline";
  shown = k; slider.value = k;
  label.textContent = "step " + k + " / {last}, return " + returns[k];
}}
slider.oninput = () => show(Number(slider.value));
document.getElementById("play").onclick = () => {{
  if (timer) {{ clearInterval(timer); timer = null; return; }}
  timer = setInterval(() => show(shown < {last} ? shown + 1 : 0), {ms});
}};
show(0);
</script>
</body></html>
"#,
        title = escape(&r.title),
        last = r.frames.len() - 1,
        returns = returns.join(","),
        ms = (step_seconds * 1000.0).round(),
    )
}
