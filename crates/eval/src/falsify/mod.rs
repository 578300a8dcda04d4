//! Falsification: search a scene family for runs that break its requirements, shrink each
//! one found to its simplest concrete scene, and find where along each parameter it starts
//! to fail (`parallax falsify`).
//!
//! * **The space** ([`Target`]): every distribution of the scene file and its includes
//!   (`uniform`: its range; `normal`: mean ± 3 sd; `choice`: its items) and every `--vary
//!   key=lo..hi` range of a scene key, each a [`Dimension`] with a nominal value (a range's
//!   middle, a normal's mean, a choice's first item, a varied key's own value when in range).
//! * **The requirement**: the scene's `[expect]` (its checks and `require`s; `known_failure`
//!   set aside — the search is for the failures), or, for a family without one,
//!   `collided = false`. A run's robustness is its checks' smallest ([`crate::Check`]): the
//!   search climbs down it before anything fails.
//! * **The search** ([`search`]): a Latin hypercube, then the cross-entropy method, parallel
//!   over the workers, deterministic for a seed; or `random`, as a sweep draws.
//! * **Shrinking** ([`shrink`]): obstacles removed, motions stopped, values moved to their
//!   nominal and rounded, the duration cut — each step kept only while the run still fails;
//!   then the **boundary** along every dimension, by bisection.
//! * **Output**: every run's line in `falsify.jsonl` (a second call with the same arguments
//!   resumes from it), each failure a concrete scene `failure-K.toml` (values written in,
//!   `[expect]` that fails today, the cause in its header) that `parallax check` accepts and
//!   `parallax run` reproduces, its decisive frame, `falsify.json` and `report.html`.
//!
//! Calls the simulator; bends no scene to pass.

mod page;
pub mod search;
pub mod shrink;

pub use page::{Explored, Failure, Falsification, IslandRuns, Runs};
pub use search::Method;
pub use shrink::{Boundary, Edge, Shrunk};

use crate::{EvalError, StagePool};
use parallax_scene::load::{Drawn, Law};
use parallax_scene::{Expect, Scene};
use parallax_sim::{RunOptions, RunSummary};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// What one dimension of the space ranges over (in JSON `{"kind": "range", "lo": …}` or
/// `{"kind": "items", "items": […]}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Domain {
    /// Numbers in `[lo, hi]` (whole ones for `integer`); `normal` is the law a sweep draws
    /// them by (mean, sd), when not uniform.
    Range { lo: f64, hi: f64, integer: bool, normal: Option<[f64; 2]> },
    /// One of the items, as written.
    Items { items: Vec<String> },
}

impl Domain {
    /// The value at `u` in [0, 1] along it.
    pub fn at(&self, u: f64) -> Drawn {
        let u = u.clamp(0.0, 1.0);
        match self {
            Domain::Range { lo, hi, integer, .. } => {
                let v = lo + u * (hi - lo);
                Drawn::Number(if *integer { v.round() } else { v })
            }
            Domain::Items { items } => Drawn::Item(((u * items.len() as f64) as usize).min(items.len() - 1)),
        }
    }

    /// Where `v` lies along it, in [0, 1].
    pub fn unit(&self, v: Drawn) -> f64 {
        match (self, v) {
            (Domain::Range { lo, hi, .. }, Drawn::Number(x)) if hi > lo => ((x - lo) / (hi - lo)).clamp(0.0, 1.0),
            (Domain::Items { items }, Drawn::Item(i)) => (i as f64 + 0.5) / items.len() as f64,
            _ => 0.5,
        }
    }

    /// A value drawn as a sweep draws it: by the distribution's own law.
    pub fn draw(&self, rng: &mut impl Rng) -> Drawn {
        match self {
            Domain::Range { normal: Some([mean, sd]), .. } => {
                let z: f64 = rng.sample(rand_distr::StandardNormal);
                Drawn::Number(mean + sd * z)
            }
            Domain::Range { lo, hi, integer: true, .. } => {
                Drawn::Number(rng.random_range(*lo as i64..=*hi as i64) as f64)
            }
            Domain::Range { lo, hi, .. } => Drawn::Number(lo + (hi - lo) * rng.random::<f64>()),
            Domain::Items { items } => Drawn::Item(rng.random_range(0..items.len())),
        }
    }
}

/// One dimension of the space searched.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dimension {
    /// The scene key it sets: `robot.speed`, `obstacle[0].at[0]`.
    pub key: String,
    /// Where it comes from: `file:line:col` of a distribution, or `--vary`.
    pub from: String,
    pub domain: Domain,
    /// The value shrinking moves toward.
    pub nominal: Drawn,
    /// The obstacle it belongs to (a removed obstacle's dimensions no longer matter).
    pub obstacle: Option<usize>,
}

/// `--vary key=lo..hi`: a scene key searched over a range.
#[derive(Debug, Clone, PartialEq)]
pub struct Vary {
    pub key: String,
    pub lo: f64,
    pub hi: f64,
}

impl std::str::FromStr for Vary {
    type Err = String;
    fn from_str(s: &str) -> Result<Vary, String> {
        let bad = || format!("`{s}`: want KEY=LO..HI, e.g. speed=1..10 or controller.latency_s=0.1..0.5");
        let (key, range) = s.split_once('=').ok_or_else(bad)?;
        let (lo, hi) = range.split_once("..").ok_or_else(bad)?;
        let num = |t: &str| t.trim().parse::<f64>().ok().filter(|v| v.is_finite());
        let (Some(lo), Some(hi)) = (num(lo), num(hi)) else { return Err(bad()) };
        if key.trim().is_empty() || lo >= hi {
            return Err(format!("`{s}`: the range needs LO < HI"));
        }
        Ok(Vary { key: key.trim().to_owned(), lo, hi })
    }
}

/// `--set key=value`: a scene key held at a value for every run (the value as TOML: `4.0`,
/// `"stopping-distance"`, `true`; a bare word is a string).
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    pub key: String,
    pub value: toml::Value,
}

impl std::str::FromStr for Setting {
    type Err = String;
    fn from_str(s: &str) -> Result<Setting, String> {
        let (key, value) = s
            .split_once('=')
            .ok_or_else(|| format!("`{s}`: want KEY=VALUE, e.g. controller.policy=stopping-distance"))?;
        let value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
            Ok(mut t) => t.remove("v").expect("parsed as v"),
            Err(_) => toml::Value::String(value.to_owned()),
        };
        Ok(Setting { key: key.trim().to_owned(), value })
    }
}

/// A sweep cell in words, `speed = 5, policy = stopping-distance, tracking = true`: the axes
/// it sets.
fn cell_words(c: &crate::sweep::Cell) -> String {
    let v = serde_json::to_value(c).expect("cells serialise");
    let set: Vec<String> = v
        .as_object()
        .into_iter()
        .flatten()
        .filter(|(_, v)| !v.is_null())
        .map(|(k, v)| format!("{k} = {}", v.as_str().map_or(v.to_string(), str::to_owned)))
        .collect();
    if set.is_empty() { "the scene as it is".into() } else { set.join(", ") }
}

/// One point of the space and the simplifications of the scene on top of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// A value per dimension.
    pub values: Vec<Drawn>,
    /// Obstacles taken out (scene indices).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub removed: Vec<usize>,
    /// Moving obstacles made to stand at their motion's start.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub still: Vec<usize>,
    /// A shorter duration (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
}

/// A segment of a key path: `obstacle[0].at[1]` is key, index, key, index.
#[derive(Debug, Clone, PartialEq)]
enum Seg {
    Key(String),
    Index(usize),
}

fn parse_path(key: &str) -> Option<Vec<Seg>> {
    let mut out = vec![];
    for part in key.split('.') {
        let (name, rest) = part.split_once('[').map_or((part, ""), |(n, r)| (n, r));
        if name.is_empty() {
            return None;
        }
        out.push(Seg::Key(name.to_owned()));
        for idx in rest.split('[').filter(|s| !s.is_empty()) {
            out.push(Seg::Index(idx.strip_suffix(']')?.parse().ok()?));
        }
    }
    Some(out)
}

fn path_name(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) if s.is_empty() => s.push_str(k),
            Seg::Key(k) => s.push_str(&format!(".{k}")),
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

fn value_at<'a>(table: &'a mut toml::Table, path: &[Seg]) -> Option<&'a mut toml::Value> {
    let (Seg::Key(first), rest) = path.split_first()? else { return None };
    let mut v = table.get_mut(first)?;
    for seg in rest {
        v = match (seg, v) {
            (Seg::Key(k), toml::Value::Table(t)) => t.get_mut(k)?,
            (Seg::Index(i), toml::Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

/// Every key path of `table` to a number, a string or a boolean.
fn leaves(prefix: Vec<Seg>, v: &toml::Value, out: &mut Vec<Vec<Seg>>) {
    match v {
        toml::Value::Table(t) => {
            for (k, child) in t {
                let mut p = prefix.clone();
                p.push(Seg::Key(k.clone()));
                leaves(p, child, out);
            }
        }
        toml::Value::Array(a) if a.iter().any(|x| x.is_table() || x.is_array()) => {
            for (i, child) in a.iter().enumerate() {
                let mut p = prefix.clone();
                p.push(Seg::Index(i));
                leaves(p, child, out);
            }
        }
        _ => out.push(prefix),
    }
}

/// The key path `key` names in the scene `full`: a whole path (`robot.speed`), or a last
/// name that only one key has (`speed`). The error says what the user can write instead.
fn resolve(full: &toml::Table, key: &str, flag: &str) -> Result<Vec<Seg>, EvalError> {
    let path = parse_path(key).ok_or_else(|| {
        EvalError::Input(format!("{flag} {key}: not a key path (e.g. robot.speed, obstacle[0].at[0])"))
    })?;
    let mut all = vec![];
    leaves(vec![], &toml::Value::Table(full.clone()), &mut all);
    if value_at(&mut full.clone(), &path).is_some() {
        return Ok(path);
    }
    let same_end: Vec<&Vec<Seg>> = all.iter().filter(|p| path.len() == 1 && p.last() == path.last()).collect();
    match same_end.as_slice() {
        [one] => Ok((*one).clone()),
        [] => {
            let near = all
                .iter()
                .map(|p| path_name(p))
                .min_by_key(|p| {
                    strsim::levenshtein(p, key).min(strsim::levenshtein(p.rsplit('.').next().unwrap_or(p), key))
                })
                .unwrap_or_default();
            Err(EvalError::Input(format!("{flag} {key}: the scene has no such key; did you mean `{near}`?")))
        }
        many => {
            let names: Vec<String> = many.iter().map(|p| format!("`{}`", path_name(p))).collect();
            Err(EvalError::Input(format!(
                "{flag} {key}: several keys end so ({}); write the whole path",
                names.join(", ")
            )))
        }
    }
}

/// What falsify searches: a scene file's distributions, `--vary` ranges and `--set` values,
/// and the requirement its runs must meet.
#[derive(Debug, Clone)]
pub struct Target {
    pub file: PathBuf,
    /// The space: the file's distributions, then the varied keys.
    pub dims: Vec<Dimension>,
    /// How many of `dims` are the file's distributions.
    distributions: usize,
    /// The varied keys' paths (after the distributions) and whether they take whole numbers.
    varied: Vec<(Vec<Seg>, bool)>,
    set: Vec<(Vec<Seg>, toml::Value)>,
    /// For a plan's family: the plan's sweep cells (a dimension of their own, the last, when
    /// there are several) and its duration.
    plan: Option<(Vec<crate::sweep::Cell>, Option<f64>)>,
    /// What every run must show.
    pub expect: Expect,
    /// Obstacles of the scene, and which of them move.
    obstacles: usize,
    moving: Vec<usize>,
}

impl Target {
    /// The target as the command line names it: a scene file, or a plan's family
    /// (`PLAN.toml#FAMILY`, or a plan of one family).
    pub fn open(spec: &str, vary: &[Vary], set: &[Setting]) -> Result<Target, EvalError> {
        let (path, family) = match spec.rsplit_once('#') {
            Some((p, f)) => (Path::new(p), Some(f)),
            None => (Path::new(spec), None),
        };
        let is_plan = std::fs::read_to_string(path)
            .ok()
            .and_then(|t| toml::from_str::<toml::Table>(&t).ok())
            .is_some_and(|t| t.contains_key("family"));
        match (is_plan, family) {
            (true, family) => Target::of_plan(path, family, vary, set),
            (false, None) => Target::new(path, vary, set),
            (false, Some(_)) => Err(EvalError::Input(format!(
                "{}: not a plan (no [[family]]): `#FAMILY` names a plan's family",
                path.display()
            ))),
        }
    }

    /// The space of `file` with `vary` and `set`; every bad argument is one line (bad input).
    pub fn new(file: &Path, vary: &[Vary], set: &[Setting]) -> Result<Target, EvalError> {
        Target::with_plan(file, None, vary, set)
    }

    /// The space of a plan's family (`PLAN.toml#FAMILY`; a plan of one family needs no
    /// name): the family's scene and distributions, the plan's `duration_s`, and its sweep
    /// cells as one more dimension (its items the cells, the first nominal) when there are
    /// several; `vary` and `set` on top.
    pub fn of_plan(plan: &Path, family: Option<&str>, vary: &[Vary], set: &[Setting]) -> Result<Target, EvalError> {
        let p = crate::sweep::Plan::from_file(plan)?;
        let names: Vec<&str> = p.families.iter().map(|f| f.name.as_str()).collect();
        let index = match family {
            Some(name) => names.iter().position(|n| *n == name).ok_or_else(|| {
                EvalError::Input(format!("{}: no family `{name}`; it has {}", plan.display(), names.join(", ")))
            })?,
            None if names.len() == 1 => 0,
            None => {
                return Err(EvalError::Input(format!(
                    "{}: name the family to search, {}#FAMILY: it has {}",
                    plan.display(),
                    plan.display(),
                    names.join(", ")
                )));
            }
        };
        let mut cells: Vec<crate::sweep::Cell> = vec![];
        for r in p.runs().into_iter().filter(|r| r.family == index) {
            if !cells.contains(&r.cell) {
                cells.push(r.cell);
            }
        }
        let file = p.families[index].scene.clone();
        Target::with_plan(&file, Some((cells, p.duration_s)), vary, set)
    }

    fn with_plan(
        file: &Path,
        plan: Option<(Vec<crate::sweep::Cell>, Option<f64>)>,
        vary: &[Vary],
        set: &[Setting],
    ) -> Result<Target, EvalError> {
        let input = |e: parallax_scene::SceneError| EvalError::Input(e.to_string());
        let found = Scene::distributions(file).map_err(input)?;
        let mut dims: Vec<Dimension> = found
            .iter()
            .map(|d| {
                let (domain, nominal) = match &d.law {
                    Law::Uniform { lo, hi, integer } => {
                        let mid = (lo + hi) / 2.0;
                        let mid = if *integer { mid.round() } else { shrink::tidy(mid, 1e-9) };
                        (Domain::Range { lo: *lo, hi: *hi, integer: *integer, normal: None }, Drawn::Number(mid))
                    }
                    Law::Normal { mean, sd } => (
                        Domain::Range {
                            lo: mean - 3.0 * sd,
                            hi: mean + 3.0 * sd,
                            integer: false,
                            normal: Some([*mean, *sd]),
                        },
                        Drawn::Number(*mean),
                    ),
                    Law::Choice { items } => (Domain::Items { items: items.clone() }, Drawn::Item(0)),
                };
                let from = format!("{}:{}:{}", d.file.display(), d.line, d.col);
                Dimension { key: d.key.clone(), from, domain, nominal, obstacle: d.obstacle }
            })
            .collect();
        let nominal: Vec<Drawn> = dims.iter().map(|d| d.nominal).collect();
        let mut scene = Scene::from_file_drawn(file, &nominal).map_err(input)?;
        if let Some((cells, duration)) = &plan {
            crate::sweep::apply_cell(&mut scene, &cells[0])?;
            if let Some(d) = duration {
                scene.duration_s = *d;
            }
        }
        let full = scene.to_table();
        let mut set_paths = vec![];
        for s in set {
            set_paths.push((resolve(&full, &s.key, "--set")?, s.value.clone()));
        }
        let mut varied = vec![];
        for v in vary {
            let path = resolve(&full, &v.key, "--vary")?;
            let name = path_name(&path);
            let own = match value_at(&mut full.clone(), &path) {
                Some(toml::Value::Float(x)) => (*x, false),
                Some(toml::Value::Integer(i)) => (*i as f64, true),
                _ => return Err(EvalError::Input(format!("--vary {}: `{name}` is not a number", v.key))),
            };
            let (lo, hi) = if own.1 { (v.lo.ceil(), v.hi.floor()) } else { (v.lo, v.hi) };
            if lo >= hi {
                return Err(EvalError::Input(format!(
                    "--vary {}={}..{}: `{name}` takes whole numbers, and the range holds fewer than two",
                    v.key, v.lo, v.hi
                )));
            }
            let nominal = if (lo..=hi).contains(&own.0) { own.0 } else { (lo + hi) / 2.0 };
            let nominal = if own.1 { nominal.round() } else { nominal };
            varied.push((path, own.1));
            dims.push(Dimension {
                key: name,
                from: "--vary".into(),
                domain: Domain::Range { lo, hi, integer: own.1, normal: None },
                nominal: Drawn::Number(nominal),
                obstacle: None,
            });
        }
        if let Some((cells, _)) = plan.as_ref().filter(|(cells, _)| cells.len() > 1) {
            dims.push(Dimension {
                key: "sweep cell".into(),
                from: "the plan's [sweep]".into(),
                domain: Domain::Items { items: cells.iter().map(cell_words).collect() },
                nominal: Drawn::Item(0),
                obstacle: None,
            });
        }
        if dims.is_empty() {
            return Err(EvalError::Input(format!(
                "{}: nothing to vary — the scene has no distributions ({{ uniform = [lo, hi] }}, …); give --vary KEY=LO..HI",
                file.display()
            )));
        }
        let mut expect = scene.expect.clone().unwrap_or_default();
        expect.known_failure = None;
        if !expect.has_checks() && !expect.segmenter.values().any(Expect::has_checks) {
            expect = Expect { collided: Some(false), ..Expect::default() };
        }
        let target = Target {
            file: file.to_owned(),
            distributions: found.len(),
            dims,
            varied,
            set: set_paths,
            plan,
            expect,
            obstacles: scene.obstacles.len(),
            moving: scene.obstacles.iter().enumerate().filter(|(_, o)| o.motion.is_some()).map(|(i, _)| i).collect(),
        };
        // Every varied range must give valid scenes at both ends.
        let here = std::env::temp_dir().join("falsify-check.toml");
        for (k, v) in vary.iter().enumerate() {
            let i = target.distributions + k;
            for end in [target.dims[i].domain.at(0.0), target.dims[i].domain.at(1.0)] {
                let mut c = target.nominal();
                c.values[i] = end;
                target
                    .made(&c, "check", &here)
                    .map_err(|e| EvalError::Input(format!("--vary {}={}..{}: {}", v.key, v.lo, v.hi, e.message)))?;
            }
        }
        if vary.is_empty() && !set.is_empty() {
            target.made(&target.nominal(), "check", &here).map_err(|e| {
                let given: Vec<String> = set.iter().map(|s| format!("--set {}={}", s.key, s.value)).collect();
                EvalError::Input(format!("{}: {}", given.join(" "), e.message))
            })?;
        }
        Ok(target)
    }

    /// Every dimension at its nominal value, nothing removed.
    pub fn nominal(&self) -> Candidate {
        Candidate {
            values: self.dims.iter().map(|d| d.nominal).collect(),
            removed: vec![],
            still: vec![],
            duration_s: None,
        }
    }

    /// The concrete scene of `c`, named `name`, as the file `at` would hold it: the scene and
    /// its text (distributions, `--vary` and `--set` written in; no `[expect]` changes).
    pub fn scene(&self, c: &Candidate, name: &str, at: &Path) -> Result<(Scene, String), EvalError> {
        self.made(c, name, at).map_err(|e| EvalError::Input(e.to_string()))
    }

    /// [`Target::scene`], its error the scene's.
    fn made(&self, c: &Candidate, name: &str, at: &Path) -> Result<(Scene, String), parallax_scene::SceneError> {
        let mut base = Scene::from_file_drawn(&self.file, &c.values[..self.distributions])?;
        if let Some((cells, duration)) = &self.plan {
            let k = match c.values.get(self.distributions + self.varied.len()) {
                Some(Drawn::Item(k)) => *k,
                _ => 0,
            };
            let cell = cells.get(k).unwrap_or(&cells[0]);
            crate::sweep::apply_cell(&mut base, cell).map_err(|e| {
                parallax_scene::SceneError::plain(&self.file, format!("the plan's sweep cell {k}: {e}"))
            })?;
            if let Some(d) = duration {
                base.duration_s = *d;
            }
        }
        let mut full = base.to_table();
        for (path, value) in &self.set {
            *value_at(&mut full, path).expect("resolved against this scene") = value.clone();
        }
        for ((path, integer), v) in self.varied.iter().zip(&c.values[self.distributions..]) {
            let x = match *v {
                Drawn::Number(x) => x,
                Drawn::Item(i) => i as f64,
            };
            *value_at(&mut full, path).expect("resolved against this scene") =
                if *integer { toml::Value::Integer(x.round() as i64) } else { toml::Value::Float(x) };
        }
        if let Some(toml::Value::Array(obstacles)) = full.get_mut("obstacle") {
            for &i in &c.still {
                if let Some(toml::Value::Table(o)) = obstacles.get_mut(i) {
                    for k in ["motion", "start", "stop"] {
                        o.remove(k);
                    }
                }
            }
            let mut removed = c.removed.clone();
            removed.sort_unstable();
            for &i in removed.iter().rev() {
                if i < obstacles.len() {
                    obstacles.remove(i);
                }
            }
        }
        if let Some(d) = c.duration_s {
            full.insert("duration_s".into(), toml::Value::Float(d));
        }
        full.insert("name".into(), toml::Value::String(name.to_owned()));
        full.remove("expect");
        let text = parallax_scene::write::to_toml(&full);
        let scene = Scene::from_str_named(&text, at)?;
        Ok((scene, text))
    }

    /// The scene file of failure `c`: a header saying what fails and why, the scene, and the
    /// requirement (which fails today) as its `[expect]`.
    fn failure_file(&self, c: &Candidate, name: &str, at: &Path, header: &str) -> Result<(Scene, String), EvalError> {
        let (_, text) = self.scene(c, name, at)?;
        let mut expect = toml::Table::new();
        expect.insert("expect".into(), toml::Value::try_from(&self.expect).expect("an expectation is a TOML table"));
        let text = format!("{header}{text}\n{}", toml::to_string(&expect).expect("a TOML table writes"));
        let scene = Scene::from_str_named(&text, at).map_err(|e| EvalError::Input(e.to_string()))?;
        Ok((scene, text))
    }
}

/// One run of the search: the point, and how far it was from failing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    pub candidate: Candidate,
    /// The smallest robustness of the requirement's checks (< 0: it fails).
    pub robustness: f64,
    pub failed: bool,
    /// The check of that smallest robustness, as `key wanted` (`collided false`).
    pub check: String,
    /// How the run ended, in words.
    pub ending: String,
    /// Its cause from ground truth (`docs/causes.md`), with the numbers behind it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cause: Option<parallax_sim::cause::Diagnosis>,
    /// When it ended (s of simulated time).
    pub end_s: f64,
}

/// How a falsification is made.
#[derive(Debug, Clone)]
pub struct Options {
    /// Runs of the search (shrinking and boundaries come on top).
    pub budget: u64,
    pub seed: u64,
    pub method: Method,
    /// Stop the search at its first failure (for measuring runs to the first failure).
    pub stop_at_first: bool,
    /// How many of the failures found are shrunk and written.
    pub failures: usize,
    /// Bisection steps of each boundary.
    pub boundary_steps: u32,
    /// Diagnose each shrunk failure as `parallax explain` does (up to 15 runs each).
    pub explain: bool,
    /// Workers (runs at once).
    pub jobs: usize,
    /// The command line's run options (backend, segmenter, programs).
    pub run: RunOptions,
    /// Discard the runs in the output folder that another target or requirement made.
    pub force: bool,
    /// How the search is split over machines: one island's search only, or the merge of
    /// every island's (then shrinking, boundaries, the report); none: all here.
    pub split: Split,
}

/// A search split over machines (`--shard K/N`, then `--merge N`): N independent searches
/// (islands) over the same space, island K from seed `seed + K` with its share of the
/// budget (the shares add up to it), each writing its own runs; the merge reads them all —
/// every island must be there — and shrinks the failures of their runs taken in island
/// order. Deterministic for the seed and N, whichever machine runs which island; not the same
/// search as one island of the whole budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Split {
    #[default]
    None,
    Island(crate::sweep::Shard),
    Merge(u64),
}

impl Split {
    /// The runs file this process appends to.
    fn log(&self, out: &Path) -> PathBuf {
        match self {
            Split::Island(s) => out.join(format!("falsify-{}-of-{}.jsonl", s.k, s.n)),
            _ => out.join("falsify.jsonl"),
        }
    }
}

/// What one island's search found (`island-K-of-N.json`), for the merge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Island {
    pub shard: u64,
    pub of: u64,
    pub seed: u64,
    pub budget: u64,
    pub method: Method,
    /// Its run (1-based) that failed first.
    pub first_failure: Option<u64>,
    pub trials: Vec<Trial>,
}

fn island_file(out: &Path, k: u64, n: u64) -> PathBuf {
    out.join(format!("island-{k}-of-{n}.json"))
}

/// The file in an output folder that names what its runs are of.
pub const FINGERPRINT_FILE: &str = "target.sha256";

impl Target {
    /// What a run's answer depends on beyond its point: the scene file as loaded, the space,
    /// the `--set` values, the requirement and the system under test.
    fn fingerprint(&self, opts: &RunOptions) -> String {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        let nominal = Scene::from_file_drawn(&self.file, &self.nominal().values[..self.distributions]);
        h.update(nominal.map(|s| serde_json::to_vec(&s).expect("scenes serialise")).unwrap_or_default());
        h.update(serde_json::to_vec(&self.dims).expect("dimensions serialise"));
        h.update(format!("{:?}|{:?}", self.set, self.varied));
        h.update(serde_json::to_vec(&self.expect).expect("expectations serialise"));
        h.update(format!("{:?}|{:?}|{:?}", opts.segmenter, opts.detector_cmd, opts.controller_cmd));
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Makes `out` the folder of `target`'s runs (its fingerprint written); one that holds runs
/// of something else is refused, unless `force`, which discards them.
fn claim(target: &Target, opts: &Options, out: &Path) -> Result<(), EvalError> {
    let mine = target.fingerprint(&opts.run);
    let path = out.join(FINGERPRINT_FILE);
    let theirs = std::fs::read_to_string(&path).ok();
    if theirs.as_deref().map(str::trim) == Some(mine.as_str()) {
        return Ok(());
    }
    // Runs (`falsify*.jsonl`) and islands' findings (`island-*.json`) of whatever made them.
    let mut made = vec![];
    for entry in std::fs::read_dir(out).map_err(EvalError::write(out))? {
        let p = entry.map_err(EvalError::write(out))?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if (name.starts_with("falsify") && name.ends_with(".jsonl"))
            || (name.starts_with("island-") && name.ends_with(".json"))
        {
            made.push(p);
        }
    }
    if (theirs.is_some() || !made.is_empty()) && !opts.force {
        return Err(EvalError::Input(format!(
            "{} holds the runs of another target, space or requirement: use another --out folder, or --force to discard them",
            out.display()
        )));
    }
    for p in made {
        std::fs::remove_file(&p).map_err(EvalError::write(&p))?;
    }
    std::fs::write(&path, format!("{mine}\n")).map_err(EvalError::write(&path))
}

/// The runs, each made once: an answer already in `falsify.jsonl` is taken from there.
struct Runner<'a> {
    target: &'a Target,
    opts: RunOptions,
    stages: StagePool,
    made: Mutex<HashMap<String, Trial>>,
    log: Mutex<std::fs::File>,
    log_path: PathBuf,
    scratch: PathBuf,
}

impl Runner<'_> {
    fn run(&self, c: &Candidate) -> Result<Trial, EvalError> {
        let key = serde_json::to_string(c).expect("candidates serialise");
        if let Some(t) = self.made.lock().expect("runs lock").get(&key) {
            return Ok(t.clone());
        }
        let (scene, _) = self.target.scene(c, "falsify", &self.scratch)?;
        let summary = self
            .stages
            .run(&scene, &self.opts)
            .and_then(RunSummary::failed)
            .map_err(EvalError::sim(format!("falsify run {key}")))?;
        let trial = self.judge(c, &scene, &summary)?;
        let line = serde_json::to_string(&trial).expect("trials serialise");
        let mut log = self.log.lock().expect("log lock");
        writeln!(log, "{line}").and_then(|_| log.flush()).map_err(EvalError::write(&self.log_path))?;
        self.made.lock().expect("runs lock").insert(key, trial.clone());
        Ok(trial)
    }

    fn judge(&self, c: &Candidate, scene: &Scene, s: &RunSummary) -> Result<Trial, EvalError> {
        let kind = self.opts.segmenter_for(scene).map_err(EvalError::sim(&scene.name))?.kind();
        let checks = crate::check(&self.target.expect.for_segmenter(kind), s);
        let worst = checks.iter().min_by(|a, b| a.robustness.total_cmp(&b.robustness));
        let robustness = worst.map_or(f64::INFINITY, |w| w.robustness);
        Ok(Trial {
            candidate: c.clone(),
            robustness,
            failed: robustness < 0.0,
            check: worst.map_or(String::new(), |w| format!("{} {}", w.name, w.wanted)),
            ending: crate::explain::Ending::of(s).words,
            cause: s.cause.clone(),
            end_s: s.sim_time_s,
        })
    }
}

/// Searches `target` (`opts.budget` runs), shrinks up to `opts.failures` of the failures
/// found, finds their boundaries and writes everything to `out`; `done(runs)` after each run.
pub fn falsify(
    target: &Target,
    opts: &Options,
    out: &Path,
    done: &(dyn Fn(u64) + Sync),
) -> Result<Falsification, EvalError> {
    if opts.budget == 0 {
        return Err(EvalError::Input("--budget 0: the search needs at least one run".into()));
    }
    std::fs::create_dir_all(out).map_err(EvalError::write(out))?;
    claim(target, opts, out)?;
    let log_path = opts.split.log(out);
    let mut made = HashMap::new();
    for entry in std::fs::read_dir(out).map_err(EvalError::write(out))? {
        let p = entry.map_err(EvalError::write(out))?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.starts_with("falsify") && name.ends_with(".jsonl") {
            // Another island's file may be being written: only this process's is repaired.
            made.extend(read_log(&p, p == log_path)?);
        }
    }
    let log =
        std::fs::OpenOptions::new().create(true).append(true).open(&log_path).map_err(EvalError::write(&log_path))?;
    let run_opts = RunOptions { record: None, baseline_every: None, ..opts.run.clone() };
    crate::on_joined_pool(opts.jobs, || {
        let runner = Runner {
            target,
            opts: run_opts,
            stages: StagePool::default(),
            made: Mutex::new(made),
            log: Mutex::new(log),
            log_path: log_path.clone(),
            scratch: out.join("run.toml"),
        };
        let count = std::sync::atomic::AtomicU64::new(0);
        let run = |c: &Candidate| {
            let t = runner.run(c);
            done(count.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
            t
        };
        make(target, opts, out, &runner, &run)
    })?
}

/// The trials of an earlier call, by candidate (a torn last line is dropped, and with
/// `repair` cut from the file).
fn read_log(path: &Path, repair: bool) -> Result<HashMap<String, Trial>, EvalError> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(HashMap::new()) };
    let mut out = HashMap::new();
    let complete = text.rfind('\n').map_or("", |i| &text[..i]);
    for (n, line) in complete.lines().enumerate() {
        let t: Trial = serde_json::from_str(line)
            .map_err(|e| EvalError::Input(format!("{}:{}: not a falsify run: {e}", path.display(), n + 1)))?;
        out.insert(serde_json::to_string(&t.candidate).expect("candidates serialise"), t);
    }
    if repair && !text.is_empty() && !text.ends_with('\n') {
        std::fs::write(path, if complete.is_empty() { String::new() } else { format!("{complete}\n") })
            .map_err(EvalError::write(path))?;
    }
    Ok(out)
}

/// The search itself: `budget` runs from `seed`, in batches of the workers' number; every
/// run in order, and the one (1-based) that failed first.
fn search_runs(
    target: &Target,
    opts: &Options,
    seed: u64,
    budget: u64,
    run: &(dyn Fn(&Candidate) -> Result<Trial, EvalError> + Sync),
) -> Result<(Vec<Trial>, Option<u64>), EvalError> {
    let mut search = search::Search::new(&target.dims, opts.method, seed, initial_runs(budget));
    let batch = opts.jobs.max(2);
    let mut explored: Vec<Trial> = vec![];
    let mut first_failure = None;
    while (explored.len() as u64) < budget && !(opts.stop_at_first && first_failure.is_some()) {
        let n = batch.min((budget - explored.len() as u64) as usize);
        let points = search.propose(n);
        let trials: Vec<Trial> = points
            .into_par_iter()
            .map(|values| run(&Candidate { values, removed: vec![], still: vec![], duration_s: None }))
            .collect::<Result<_, _>>()?;
        for t in trials {
            search.tell(&t.candidate.values, t.robustness);
            if t.failed && first_failure.is_none() {
                first_failure = Some(explored.len() as u64 + 1);
            }
            explored.push(t);
        }
    }
    Ok((explored, first_failure))
}

fn island_of(i: &Island) -> page::IslandRuns {
    page::IslandRuns {
        shard: i.shard,
        of: i.of,
        seed: i.seed,
        runs: i.trials.len() as u64,
        first_failure: i.first_failure,
    }
}

/// `falsify.json`'s content.
#[allow(clippy::too_many_arguments)]
fn summary(
    target: &Target,
    opts: &Options,
    runs: Runs,
    first_failure: Option<u64>,
    failures: Vec<Failure>,
    boundaries: Vec<Boundary>,
    explored: &[Trial],
    islands: Vec<page::IslandRuns>,
) -> Falsification {
    Falsification {
        target: target.file.display().to_string(),
        method: opts.method,
        seed: opts.seed,
        budget: opts.budget,
        requirement: target.expect.clone(),
        space: target.dims.clone(),
        runs,
        first_failure,
        islands,
        failures,
        boundaries,
        explored: explored
            .iter()
            .map(|t| Explored { values: t.candidate.values.clone(), robustness: t.robustness, failed: t.failed })
            .collect(),
    }
}

/// Runs of the Latin hypercube before the cross-entropy method takes over.
fn initial_runs(budget: u64) -> usize {
    (budget / 6).clamp(4, 12) as usize
}

/// The falsification itself, on the pool's workers: search, shrink, write, bisect.
fn make(
    target: &Target,
    opts: &Options,
    out: &Path,
    runner: &Runner,
    run: &(dyn Fn(&Candidate) -> Result<Trial, EvalError> + Sync),
) -> Result<Falsification, EvalError> {
    let (explored, first_failure, islands) = match opts.split {
        Split::None => {
            let (explored, first) = search_runs(target, opts, opts.seed, opts.budget, run)?;
            (explored, first, vec![])
        }
        Split::Island(shard) => {
            let budget = opts.budget / shard.n + u64::from(shard.k < opts.budget % shard.n);
            let seed = opts.seed + shard.k;
            let (trials, first_failure) = search_runs(target, opts, seed, budget, run)?;
            let island =
                Island { shard: shard.k, of: shard.n, seed, budget, method: opts.method, first_failure, trials };
            let path = island_file(out, shard.k, shard.n);
            std::fs::write(&path, serde_json::to_string(&island).expect("islands serialise") + "\n")
                .map_err(EvalError::write(&path))?;
            let runs =
                Runs { search: island.trials.len() as u64, total: island.trials.len() as u64, ..Runs::default() };
            return Ok(summary(
                target,
                opts,
                runs,
                first_failure,
                vec![],
                vec![],
                &island.trials,
                vec![island_of(&island)],
            ));
        }
        Split::Merge(n) => {
            let mut explored = vec![];
            let mut islands = vec![];
            for k in 0..n {
                let path = island_file(out, k, n);
                let text = std::fs::read_to_string(&path).map_err(|_| {
                    EvalError::Input(format!(
                        "{}: no island {k} of {n} — run `parallax falsify … --shard {k}/{n}` with the same arguments first",
                        path.display()
                    ))
                })?;
                let island: Island = serde_json::from_str(&text)
                    .map_err(|e| EvalError::Input(format!("{}: not an island of falsify: {e}", path.display())))?;
                let share = opts.budget / n + u64::from(k < opts.budget % n);
                if island.seed != opts.seed + k || island.budget != share || island.method != opts.method {
                    return Err(EvalError::Input(format!(
                        "{}: searched with another --seed, --budget or --method than this merge's",
                        path.display()
                    )));
                }
                islands.push(island_of(&island));
                explored.extend(island.trials);
            }
            let first = explored.iter().position(|t| t.failed).map(|i| i as u64 + 1);
            (explored, first, islands)
        }
    };
    // The failures to shrink: the first found, the one of lowest robustness, then the others
    // in the order found.
    let mut chosen: Vec<usize> = vec![];
    let failing: Vec<usize> = (0..explored.len()).filter(|&i| explored[i].failed).collect();
    let lowest = failing.iter().copied().min_by(|&a, &b| explored[a].robustness.total_cmp(&explored[b].robustness));
    for i in failing.first().copied().into_iter().chain(lowest).chain(failing.iter().copied()) {
        if chosen.len() < opts.failures && !chosen.contains(&i) {
            chosen.push(i);
        }
    }
    let mut runs = Runs { search: explored.len() as u64, ..Runs::default() };
    let mut failures: Vec<Failure> = vec![];
    let mut boundaries = vec![];
    let mut shrunk_points: Vec<Candidate> = vec![];
    for i in chosen {
        let s = shrink::shrink(target, &explored[i], run)?;
        runs.shrink += s.runs;
        if shrunk_points.contains(&s.trial.candidate) {
            continue;
        }
        shrunk_points.push(s.trial.candidate.clone());
        let k = failures.len() + 1;
        let name = format!("failure-{k}");
        let file = out.join(format!("{name}.toml"));
        let t = &s.trial;
        let cause = t.cause.as_ref().map_or("none named".into(), |c| format!("{} — {}", c.cause.name(), c.detail));
        let header = format!(
            "# Written by `parallax falsify {}` (search run {} of seed {}), shrunk to its simplest failing form.\n\
             # It fails `{}` (robustness {:.3}): {}.\n# Cause from ground truth: {cause}.\n\
             # Shrunk by: {}.\n# Fix the behaviour, or declare it in [expect] known_failure, before adding it to a suite.\n",
            target.file.display(),
            i + 1,
            opts.seed,
            t.check,
            t.robustness,
            t.ending,
            if s.steps.is_empty() { "nothing (every simplification passed)".into() } else { s.steps.join("; ") },
        );
        let (scene, text) = target.failure_file(&t.candidate, &name, &file, &header)?;
        std::fs::write(&file, &text).map_err(EvalError::write(&file))?;
        // The written file, run as `parallax run` runs it: it must fail as the search saw.
        let written = Scene::from_file(&file).map_err(|e| EvalError::Input(e.to_string()))?;
        let (summary, pictures) = runner
            .stages
            .run_pictured(&written, &runner.opts)
            .and_then(|(s, p)| Ok((s.failed()?, p)))
            .map_err(EvalError::sim(format!("{}", file.display())))?;
        runs.replays += 1;
        let again = runner.judge(&t.candidate, &scene, &summary)?;
        if again.robustness != t.robustness {
            return Err(EvalError::Runtime(format!(
                "{}: run from the file, robustness {} where the search had {}: the run is not reproducible",
                file.display(),
                again.robustness,
                t.robustness
            )));
        }
        let decisive_frame =
            pictures.decisive.map(|p| crate::results::Shot::save(out, &format!("{name}-decisive"), &p)).transpose()?;
        let explained = match opts.explain {
            // On this worker, one re-run after the other: its stages stay in this pool.
            true => Some(crate::explain::explain_run(&written, &runner.opts, &summary, &runner.stages, 1)?),
            false => None,
        };
        runs.explain += explained.as_ref().map_or(0, |e| e.trials.len() as u64);
        let b = shrink::boundaries(target, k, t, opts.boundary_steps, run)?;
        runs.boundaries +=
            b.iter().map(|b| b.probes.len() as u64 - 1).sum::<u64>() + t.candidate.duration_s.is_some() as u64;
        boundaries.extend(b);
        failures.push(Failure {
            scene: format!("{name}.toml"),
            found_at: i as u64 + 1,
            found: explored[i].candidate.values.clone(),
            robustness: t.robustness,
            check: t.check.clone(),
            ending: t.ending.clone(),
            cause: t.cause.clone(),
            shrunk: t.candidate.clone(),
            steps: s.steps,
            decisive_frame,
            explained,
        });
    }
    runs.total = runs.search + runs.shrink + runs.boundaries + runs.replays + runs.explain;
    let f = summary(target, opts, runs, first_failure, failures, boundaries, &explored, islands);
    let json = out.join("falsify.json");
    std::fs::write(&json, serde_json::to_string_pretty(&f).expect("falsifications serialise") + "\n")
        .map_err(EvalError::write(&json))?;
    let html = out.join("report.html");
    std::fs::write(&html, page::html(&f)).map_err(EvalError::write(&html))?;
    Ok(f)
}
