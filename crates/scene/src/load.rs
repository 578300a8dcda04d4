//! Reading scene files: `include`, random distributions, and errors that point into the file.
//!
//! A scene file is TOML. Two things happen before serde sees it:
//!
//! * **`include = ["base.toml"]`** (paths relative to the including file): every included file
//!   is loaded the same way (recursively; cycles are an error), then merged under this one —
//!   tables merge key by key with this file winning, the `[[obstacle]]` lists are
//!   concatenated (included first).
//! * **Distributions**: any value may be written as `{ uniform = [lo, hi] }` (integers if both
//!   bounds are integers, inclusive), `{ normal = [mean, sd] }` or `{ choice = [a, b, …] }`
//!   (any values). They are sampled at load time from a ChaCha8 generator seeded by the
//!   scene's top-level `seed` (the first file in the include chain that sets one, else 0), in
//!   file order (included files first, then by position). The same file and seed always
//!   give the same scene.
//!
//! Sampling rewrites the text; every error's position is mapped back to the original file,
//! so a bad value drawn from a distribution is reported at the distribution.
//!
//! A search over a family (`parallax falsify`) needs the distributions themselves and
//! chosen values in their place: [`Scene::distributions`] lists them in sampling order (with
//! their key and place), [`Scene::from_file_drawn`] loads the file with a [`Drawn`] value for
//! each instead of a sample.

use crate::Scene;
use crate::check::{Invalid, Seg, path_name};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::Spanned;
use toml::de::{DeTable, DeValue};

/// A scene file that could not be used. `Display` gives the one line
/// `file:line:col: message`; [`SceneError::snippet`] the offending line with a caret.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneError {
    pub file: PathBuf,
    /// 1-based line and column, when the problem has a place in the file.
    pub line_col: Option<(usize, usize)>,
    pub message: String,
    /// The source line and a caret line under the offending text.
    snippet: Option<String>,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line_col {
            Some((l, c)) => write!(f, "{}:{}:{}: {}", self.file.display(), l, c, self.message),
            None => write!(f, "{}: {}", self.file.display(), self.message),
        }
    }
}
impl std::error::Error for SceneError {}

impl SceneError {
    fn at(file: &Path, text: &str, span: Option<Range<usize>>, message: String) -> SceneError {
        let (line_col, snippet) = match span {
            Some(s) => (Some(line_col(text, s.start)), Some(caret(text, s))),
            None => (None, None),
        };
        SceneError { file: file.to_owned(), line_col, message, snippet }
    }

    /// An error about `file` as a whole, without a place in it.
    pub fn plain(file: &Path, message: String) -> SceneError {
        SceneError { file: file.to_owned(), line_col: None, message, snippet: None }
    }

    /// ```text
    ///    4 | size = [1, -2, 3]
    ///      |            ^^
    /// ```
    pub fn snippet(&self) -> Option<&str> {
        self.snippet.as_deref()
    }
}

/// Largest include depth; deeper chains are almost surely a mistake.
const MAX_INCLUDE_DEPTH: usize = 16;

/// One file of an include chain, after sampling.
struct Source {
    file: PathBuf,
    text: String,
    /// `text` with every distribution replaced by its sample.
    sampled: String,
    /// Replaced byte ranges: (in `sampled`, in `text`), in order.
    edits: Vec<(Range<usize>, Range<usize>)>,
    /// Number of `[[obstacle]]` entries in this file.
    obstacles: usize,
}

impl Source {
    /// Maps a byte range of `sampled` back to `text`.
    fn original(&self, span: Range<usize>) -> Range<usize> {
        let map = |off: usize| {
            let mut delta: isize = 0;
            for (new, old) in &self.edits {
                if off < new.start {
                    break;
                }
                if off < new.end {
                    return (old.start, Some(old.end));
                }
                delta += old.len() as isize - new.len() as isize;
            }
            ((off as isize + delta) as usize, None)
        };
        let (start, whole) = map(span.start);
        let end = whole.unwrap_or_else(|| map(span.end).0.max(start));
        start..end
    }

    fn error(&self, span: Option<Range<usize>>, message: String) -> SceneError {
        SceneError::at(&self.file, &self.text, span.map(|s| self.original(s)), message)
    }
}

impl Scene {
    /// Reads, samples, merges and validates a scene file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Scene, SceneError> {
        let path = path.as_ref();
        let text = read(path, None)?;
        Scene::from_str_named(&text, path)
    }

    /// Like [`Scene::from_file`], with `seed` in place of the file's: another member of the
    /// family the file's distributions describe (the scene's `seed` becomes `seed`).
    pub fn from_file_seeded(path: impl AsRef<Path>, seed: u64) -> Result<Scene, SceneError> {
        let path = path.as_ref();
        let text = read(path, None)?;
        load(&text, path, Some(seed))
    }

    /// Like [`Scene::from_file`] for text already read; `file` names it in errors and is the
    /// base of relative `include` paths.
    pub fn from_str_named(text: &str, file: &Path) -> Result<Scene, SceneError> {
        load(text, file, None)
    }

    /// Every distribution of the file and its includes, in the order they are sampled (the
    /// order [`Scene::from_file_drawn`] takes their values in).
    pub fn distributions(path: impl AsRef<Path>) -> Result<Vec<Distribution>, SceneError> {
        let path = path.as_ref();
        let mut draws = Draws::List(vec![]);
        sources(&read(path, None)?, path, None, &mut draws)?;
        let Draws::List(found) = draws else { unreachable!("listing stays listing") };
        Ok(found)
    }

    /// Like [`Scene::from_file`] with `values[i]` in place of the i-th distribution's sample
    /// (a number for `uniform` — rounded for integer bounds — and `normal`, an item's index
    /// for `choice`). The scene keeps the file's seed (textures, noise).
    pub fn from_file_drawn(path: impl AsRef<Path>, values: &[Drawn]) -> Result<Scene, SceneError> {
        let path = path.as_ref();
        let text = read(path, None)?;
        let mut draws = Draws::Given(values, 0);
        let sources = sources(&text, path, None, &mut draws)?;
        let Draws::Given(_, used) = draws else { unreachable!("given stays given") };
        if used != values.len() {
            let n = values.len();
            return Err(SceneError::plain(path, format!("{n} values given for {used} distributions")));
        }
        finish(sources, path, None)
    }
}

/// A distribution written in a scene file, as [`Scene::distributions`] lists it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Distribution {
    /// Where its value goes: `robot.speed`, `obstacle[0].at[1]` (obstacles numbered as in
    /// the loaded scene, includes' first).
    pub key: String,
    /// The file that writes it, and where (1-based line and column).
    pub file: PathBuf,
    pub line: usize,
    pub col: usize,
    pub law: Law,
    /// The obstacle (loaded scene's index) whose value it is, if any.
    pub obstacle: Option<usize>,
}

/// What a distribution draws from.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Law {
    /// `{ uniform = [lo, hi] }`; integers when both bounds are.
    Uniform { lo: f64, hi: f64, integer: bool },
    /// `{ normal = [mean, sd] }`.
    Normal { mean: f64, sd: f64 },
    /// `{ choice = [a, b, …] }`: the items as written.
    Choice { items: Vec<String> },
}

/// A value put in a distribution's place.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Drawn {
    Number(f64),
    /// The index of a `choice` item.
    Item(usize),
}

/// Where the values of the distributions come from.
enum Draws<'a> {
    /// Sampled from the scene's seed.
    Seeded(Box<ChaCha8Rng>),
    /// Given, and how many have been used.
    Given(&'a [Drawn], usize),
    /// Not drawn: listed (the scene is not finished).
    List(Vec<Distribution>),
}

fn load(text: &str, file: &Path, seed_override: Option<u64>) -> Result<Scene, SceneError> {
    let mut draws = Draws::Seeded(Box::new(ChaCha8Rng::seed_from_u64(0)));
    let sources = sources(text, file, seed_override, &mut draws)?;
    finish(sources, file, seed_override)
}

/// The include chain of `file`, each with its distributions replaced by `draws` (a seeded
/// draw starts from the scene's seed, or `seed_override`).
fn sources(text: &str, file: &Path, seed_override: Option<u64>, draws: &mut Draws) -> Result<Vec<Source>, SceneError> {
    let mut chain = vec![];
    collect(file, text.to_owned(), &mut vec![], &mut chain)?;
    let seed = seed_override.or_else(|| chain.iter().rev().find_map(|(_, seed)| *seed)).unwrap_or(0);
    if let Draws::Seeded(rng) = draws {
        **rng = ChaCha8Rng::seed_from_u64(seed);
    }
    let mut out = vec![];
    let mut obstacles_before = 0;
    for (src, _) in chain {
        let s = sample(src, draws, obstacles_before)?;
        obstacles_before += s.obstacles;
        out.push(s);
    }
    Ok(out)
}

/// The scene of sampled `sources`: merged, meshes loaded, validated.
fn finish(mut sources: Vec<Source>, file: &Path, seed_override: Option<u64>) -> Result<Scene, SceneError> {
    // Each file alone must be well-formed: unknown keys and wrong types are reported in
    // the file that has them.
    let mut merged = toml::Table::new();
    for s in &mut sources {
        let one: Scene = toml::from_str(&s.sampled).map_err(|e| s.error(e.span(), suggest(e.message())))?;
        s.obstacles = one.obstacles.len();
        let table: toml::Table = toml::from_str(&s.sampled).expect("parsed just above");
        merge(&mut merged, table);
    }
    merged.remove("include");
    if let Some(seed) = seed_override {
        merged.insert("seed".into(), toml::Value::Integer(seed as i64));
    }
    let mut scene = Scene::deserialize(toml::Value::Table(merged))
        .map_err(|e| SceneError::plain(file, format!("after merging includes: {}", e.message().trim())))?;
    load_meshes(&mut scene, &sources)?;
    scene.validate().map_err(|inv| locate(&sources, &inv))?;
    Ok(scene)
}

fn read(path: &Path, from: Option<(&Source, Range<usize>)>) -> Result<String, SceneError> {
    std::fs::read_to_string(path).map_err(|e| match from {
        Some((src, span)) => src.error(Some(span), format!("cannot read included file {}: {e}", path.display())),
        None => SceneError::plain(path, format!("cannot read scene file: {e}")),
    })
}

/// Loads `file` and its includes depth-first into `out` (included files first), each with
/// the top-level `seed` it sets.
fn collect(
    file: &Path,
    text: String,
    stack: &mut Vec<PathBuf>,
    out: &mut Vec<(Source, Option<u64>)>,
) -> Result<(), SceneError> {
    let src = Source { file: file.to_owned(), text, sampled: String::new(), edits: vec![], obstacles: 0 };
    let root = DeTable::parse(&src.text).map_err(|e| src.error(e.span(), e.message().trim().to_owned()))?;
    let root = root.get_ref();
    let seed = match root.get("seed") {
        None => None,
        Some(v) => match v.get_ref().as_integer().and_then(|i| u64::from_str_radix(i.as_str(), i.radix()).ok()) {
            Some(s) => Some(s),
            None => return Err(src.error(Some(v.span()), "seed: must be an integer >= 0 (not a distribution)".into())),
        },
    };
    let mut includes = vec![];
    if let Some(v) = root.get("include") {
        let bad = || src.error(Some(v.span()), "include: must be a list of file paths, e.g. [\"base.toml\"]".into());
        let list = v.get_ref().as_array().ok_or_else(bad)?;
        for item in list.iter() {
            let name = item.get_ref().as_str().ok_or_else(bad)?;
            includes.push((name.to_owned(), item.span()));
        }
    }
    let here = std::fs::canonicalize(file).unwrap_or_else(|_| file.to_owned());
    stack.push(here);
    for (name, span) in includes {
        let path = file.parent().unwrap_or(Path::new("")).join(&name);
        let canonical = std::fs::canonicalize(&path).unwrap_or_else(|_| path.clone());
        if stack.contains(&canonical) {
            return Err(src.error(Some(span), format!("include: `{name}` includes itself (a cycle)")));
        }
        if stack.len() >= MAX_INCLUDE_DEPTH {
            return Err(src.error(Some(span), format!("include: more than {MAX_INCLUDE_DEPTH} levels deep")));
        }
        let text = read(&path, Some((&src, span)))?;
        collect(&path, text, stack, out)?;
    }
    stack.pop();
    out.push((src, seed));
    Ok(())
}

/// A distribution written in the file, at `span`.
enum Dist<'a> {
    Uniform(&'a Spanned<DeValue<'a>>),
    Normal(&'a Spanned<DeValue<'a>>),
    Choice(&'a Spanned<DeValue<'a>>),
}

/// Every distribution under `v` (whose key is `key`), with its span and key.
fn find_distributions<'a>(
    v: &'a Spanned<DeValue<'a>>,
    key: &str,
    text: &str,
    out: &mut Vec<(Range<usize>, String, Dist<'a>)>,
) {
    let join = |child: &str| if key.is_empty() { child.to_owned() } else { format!("{key}.{child}") };
    match v.get_ref() {
        DeValue::Table(t) => {
            let inline = text[v.span()].starts_with('{');
            if inline && t.len() == 1 {
                let (k, arg) = t.iter().next().expect("one entry");
                let d = match k.get_ref().as_ref() {
                    "uniform" => Some(Dist::Uniform(arg)),
                    "normal" => Some(Dist::Normal(arg)),
                    "choice" => Some(Dist::Choice(arg)),
                    _ => None,
                };
                if let Some(d) = d {
                    out.push((v.span(), key.to_owned(), d));
                    return;
                }
            }
            for (k, child) in t.iter() {
                find_distributions(child, &join(k.get_ref()), text, out);
            }
        }
        DeValue::Array(a) => {
            a.iter().enumerate().for_each(|(i, child)| find_distributions(child, &format!("{key}[{i}]"), text, out))
        }
        _ => {}
    }
}

/// Replaces every distribution in `src` by its value from `draws`; the file's obstacles are
/// numbered from `obstacles_before` in the loaded scene.
fn sample(mut src: Source, draws: &mut Draws, obstacles_before: usize) -> Result<Source, SceneError> {
    let text = src.text.clone();
    let root = DeTable::parse(&text).map_err(|e| src.error(e.span(), e.message().trim().to_owned()))?;
    let root = Spanned::new(0..text.len(), DeValue::Table(root.into_inner()));
    src.obstacles = root.get_ref().get("obstacle").and_then(|o| o.get_ref().as_array()).map_or(0, |a| a.len());
    let mut found = vec![];
    find_distributions(&root, "", &text, &mut found);
    found.sort_by_key(|(span, _, _)| span.start);

    let number = |v: &Spanned<DeValue>| -> Option<(f64, bool)> {
        match v.get_ref() {
            DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix()).ok().map(|n| (n as f64, true)),
            DeValue::Float(f) => f.as_str().parse().ok().map(|f| (f, false)),
            _ => None,
        }
    };
    let mut sampled = String::with_capacity(text.len());
    let mut edits = vec![];
    let mut last = 0;
    for (span, key, dist) in found {
        let err = |arg: &Spanned<DeValue>, what: &str| src.error(Some(arg.span()), what.to_owned());
        let law = match dist {
            Dist::Uniform(arg) | Dist::Normal(arg) => {
                let pair: Vec<_> =
                    arg.get_ref().as_array().map(|a| a.iter().filter_map(number).collect()).unwrap_or_default();
                let is_uniform = matches!(dist, Dist::Uniform(_));
                let (name, form) = if is_uniform { ("uniform", "[low, high]") } else { ("normal", "[mean, sd]") };
                let n = arg.get_ref().as_array().map_or(0, |a| a.len());
                if pair.len() != 2 || n != 2 {
                    return Err(err(arg, &format!("{name}: needs {form}, two numbers")));
                }
                let ((a, a_int), (b, b_int)) = (pair[0], pair[1]);
                if is_uniform {
                    if !(a.is_finite() && b.is_finite() && a <= b) {
                        return Err(err(arg, "uniform: needs finite [low, high] with low <= high"));
                    }
                    Law::Uniform { lo: a, hi: b, integer: a_int && b_int }
                } else {
                    if !(a.is_finite() && b.is_finite() && b >= 0.0) {
                        return Err(err(arg, "normal: needs finite [mean, sd] with sd >= 0"));
                    }
                    Law::Normal { mean: a, sd: b }
                }
            }
            Dist::Choice(arg) => match arg.get_ref().as_array() {
                Some(items) if !items.is_empty() => {
                    Law::Choice { items: items.iter().map(|i| text[i.span()].to_owned()).collect() }
                }
                _ => return Err(err(arg, "choice: needs a non-empty list of values")),
            },
        };
        let value = match draws {
            Draws::Seeded(rng) => match &law {
                Law::Uniform { lo, hi, integer: true } => rng.random_range(*lo as i64..=*hi as i64).to_string(),
                Law::Uniform { lo, hi, integer: false } => format!("{:?}", lo + (hi - lo) * rng.random::<f64>()),
                Law::Normal { mean, sd } => {
                    let z: f64 = rng.sample(rand_distr::StandardNormal);
                    format!("{:?}", mean + sd * z)
                }
                Law::Choice { items } => items[rng.random_range(0..items.len())].clone(),
            },
            Draws::Given(values, used) => {
                let Some(given) = values.get(*used) else {
                    return Err(src.error(Some(span), format!("{key}: no value given for this distribution")));
                };
                *used += 1;
                match (&law, *given) {
                    (Law::Uniform { integer: true, .. }, Drawn::Number(v)) => format!("{}", v.round() as i64),
                    (Law::Choice { items }, Drawn::Item(i)) if i < items.len() => items[i].clone(),
                    (Law::Uniform { .. } | Law::Normal { .. }, Drawn::Number(v)) if v.is_finite() => format!("{v:?}"),
                    _ => return Err(src.error(Some(span), format!("{key}: the value given ({given:?}) does not fit"))),
                }
            }
            Draws::List(list) => {
                let (line, col) = line_col(&text, span.start);
                let obstacle = obstacle_of(&key).map(|i| obstacles_before + i);
                let key = match obstacle {
                    Some(i) => format!("obstacle[{i}]{}", &key[key.find(']').map_or(0, |e| e + 1)..]),
                    None => key,
                };
                list.push(Distribution { key, file: src.file.clone(), line, col, law, obstacle });
                continue;
            }
        };
        sampled.push_str(&text[last..span.start]);
        let start = sampled.len();
        sampled.push_str(&value);
        edits.push((start..sampled.len(), span.clone()));
        last = span.end;
    }
    sampled.push_str(&text[last..]);
    src.sampled = sampled;
    src.edits = edits;
    Ok(src)
}

/// The file's obstacle index in a key `obstacle[3]…`.
fn obstacle_of(key: &str) -> Option<usize> {
    key.strip_prefix("obstacle[")?.split(']').next()?.parse().ok()
}

/// Merges `over` into `base`: tables key by key (`over` wins), `obstacle` lists concatenated.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (Some(toml::Value::Array(b)), toml::Value::Array(o)) if k == "obstacle" => b.extend(o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// The file that declares merged obstacle `i`, and the obstacle's index in that file.
fn source_of(sources: &[Source], i: usize) -> Option<(&Source, usize)> {
    let mut first = 0;
    for s in sources {
        if i < first + s.obstacles {
            return Some((s, i - first));
        }
        first += s.obstacles;
    }
    None
}

/// A mesh file's triangles in its own units, Z up, and per triangle its colour if it has one.
struct Triangles {
    vertices: Vec<[f32; 3]>,
    triangles: Vec<[u32; 3]>,
    colors: Vec<[f32; 3]>,
    animation: Option<crate::animation::Animation>,
}

/// A Wavefront OBJ file's triangles (its polygons triangulated).
fn read_obj(path: &Path) -> Result<Triangles, String> {
    let options = tobj::LoadOptions { triangulate: true, ..Default::default() };
    let (models, _) = tobj::load_obj(path, &options).map_err(|e| format!("cannot load {}: {e}", path.display()))?;
    let mut t = Triangles { vertices: vec![], triangles: vec![], colors: vec![], animation: None };
    for m in &models {
        let base = t.vertices.len() as u32;
        t.vertices.extend(m.mesh.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
        t.triangles.extend(m.mesh.indices.chunks_exact(3).map(|i| [i[0] + base, i[1] + base, i[2] + base]));
    }
    Ok(t)
}

/// A glTF 2.0 file's triangles (`.gltf` with its buffers, or `.glb`): [`gltf_triangles`].
fn read_gltf(path: &Path) -> Result<Triangles, String> {
    let cannot = |e: &dyn std::fmt::Display| format!("cannot load {}: {e}", path.display());
    // A buffer file that is not there is named (glTF's importer says only "no such file").
    let gltf::Gltf { document, blob } = gltf::Gltf::open(path).map_err(|e| cannot(&e))?;
    for b in document.buffers() {
        if let gltf::buffer::Source::Uri(uri) = b.source()
            && !uri.starts_with("data:")
            && !path.with_file_name(uri).is_file()
        {
            return Err(format!("{}: buffer {} `{uri}` not found (beside the file)", path.display(), b.index()));
        }
    }
    // The buffers only: the file is parsed once, and no texture image is decoded (the
    // triangles take base colours, not textures).
    let buffers = gltf::import_buffers(&document, path.parent(), blob).map_err(|e| cannot(&e))?;
    gltf_triangles(&document, &buffers, &path.display().to_string())
}

/// A glTF document's triangles (`name` says which file in errors): every mesh of its default
/// scene's node tree through the nodes' transforms, glTF's +Y up turned to the world's +Z up
/// (`(x, y, z)` → `(x, −z, y)`), each triangle in its primitive's base colour (linear RGB);
/// and its first animation ([`crate::animation`]), if it has one.
fn gltf_triangles(doc: &gltf::Document, buffers: &[gltf::buffer::Data], name: &str) -> Result<Triangles, String> {
    let scene = doc.default_scene().or_else(|| doc.scenes().next()).ok_or_else(|| format!("{name} has no scene"))?;
    let mut t = Triangles { vertices: vec![], triangles: vec![], colors: vec![], animation: None };
    // The tree as the animation needs it: parents before children, each node's own vertices.
    let mut nodes: Vec<crate::animation::Node> = vec![];
    let mut index_of = std::collections::HashMap::new();
    // Column-major 4 × 4 transforms, as glTF stores them.
    type M = [[f32; 4]; 4];
    let mul = |a: &M, b: &M| -> M {
        std::array::from_fn(|c| std::array::from_fn(|r| (0..4).map(|k| a[k][r] * b[c][k]).sum()))
    };
    let mut stack: Vec<(gltf::Node, M, Option<usize>)> = scene
        .nodes()
        .map(|n| (n, std::array::from_fn(|c| std::array::from_fn(|r| (c == r) as u8 as f32)), None))
        .collect();
    while let Some((node, parent, up)) = stack.pop() {
        let world = mul(&parent, &node.transform().matrix());
        let (translation, rotation, scale) = node.transform().decomposed();
        let me = nodes.len();
        index_of.insert(node.index(), me);
        let start = t.vertices.len();
        nodes.push(crate::animation::Node {
            parent: up,
            translation: translation.into(),
            rotation: glam::Quat::from_array(rotation),
            scale: scale.into(),
            translations: None,
            rotations: None,
            scales: None,
            vertices: start..start,
        });
        stack.extend(node.children().map(|c| (c, world, Some(me))));
        let Some(mesh) = node.mesh() else { continue };
        for p in mesh.primitives() {
            let mesh_name = mesh.name().map_or_else(|| format!("#{}", mesh.index()), |n| format!("`{n}`"));
            if p.mode() != gltf::mesh::Mode::Triangles {
                return Err(format!(
                    "{}: mesh {mesh_name} has a primitive of mode {:?}: only triangles are supported",
                    name,
                    p.mode()
                ));
            }
            let reader = p.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let positions = reader
                .read_positions()
                .ok_or_else(|| format!("{}: mesh {mesh_name} has a primitive without positions", name))?;
            let base = t.vertices.len() as u32;
            t.vertices.extend(positions.map(|[x, y, z]| {
                let w = |r: usize| world[0][r] * x + world[1][r] * y + world[2][r] * z + world[3][r];
                [w(0), -w(2), w(1)]
            }));
            let n = t.vertices.len() as u32 - base;
            let indices: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..n).collect(),
            };
            if indices.iter().any(|&i| i >= n) {
                return Err(format!("{}: mesh {mesh_name} has an index past its vertices", name));
            }
            let [r, g, b, _] = p.material().pbr_metallic_roughness().base_color_factor();
            for tri in indices.chunks_exact(3) {
                t.triangles.push([tri[0] + base, tri[1] + base, tri[2] + base]);
                t.colors.push([r, g, b]);
            }
        }
        nodes[me].vertices = start..t.vertices.len();
    }
    if t.triangles.is_empty() {
        return Err(format!("{} has no mesh in its scene", name));
    }
    if let Some(a) = doc.animations().next() {
        t.animation = Some(gltf_animation(a, buffers, nodes, &index_of, name)?);
    }
    Ok(t)
}

/// A glTF animation's channels on the scene tree's `nodes` (`index_of`: a file node's place
/// there), with the cycle's length and its `stride_m` (the animation's `extras`).
fn gltf_animation(
    a: gltf::Animation,
    buffers: &[gltf::buffer::Data],
    mut nodes: Vec<crate::animation::Node>,
    index_of: &std::collections::HashMap<usize, usize>,
    name: &str,
) -> Result<crate::animation::Animation, String> {
    use crate::animation::Track;
    use gltf::animation::{Interpolation, Property, util::ReadOutputs};
    let label = a.name().map_or_else(|| format!("#{}", a.index()), |n| format!("`{n}`"));
    let mut duration = 0.0f32;
    for c in a.channels() {
        let Some(&node) = index_of.get(&c.target().node().index()) else { continue };
        let step = match c.sampler().interpolation() {
            Interpolation::Linear => false,
            Interpolation::Step => true,
            Interpolation::CubicSpline => {
                return Err(format!(
                    "{name}: animation {label} has a CUBICSPLINE channel: only LINEAR and STEP are supported"
                ));
            }
        };
        let reader = c.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
        let times: Vec<f32> = reader
            .read_inputs()
            .ok_or_else(|| format!("{name}: animation {label} has a channel without times"))?
            .collect();
        if times.is_empty() || times.iter().any(|t| !t.is_finite()) || times.windows(2).any(|w| w[1] < w[0]) {
            return Err(format!("{name}: animation {label} has a channel whose times are not finite and increasing"));
        }
        duration = duration.max(*times.last().expect("not empty"));
        let outputs =
            reader.read_outputs().ok_or_else(|| format!("{name}: animation {label} has a channel without values"))?;
        let n = &mut nodes[node];
        // A track of the channel's values, as many as its times.
        fn track<T>(times: Vec<f32>, values: Vec<T>, step: bool, short: String) -> Result<Option<Track<T>>, String> {
            if values.len() < times.len() { Err(short) } else { Ok(Some(Track { times, values, step })) }
        }
        let short = format!("{name}: animation {label} has a channel with fewer values than times");
        match (c.target().property(), outputs) {
            (Property::Translation, ReadOutputs::Translations(v)) => {
                n.translations = track(times, v.map(glam::Vec3::from).collect(), step, short)?
            }
            (Property::Rotation, ReadOutputs::Rotations(v)) => {
                let values = v.into_f32().map(|q| glam::Quat::from_array(q).normalize()).collect();
                n.rotations = track(times, values, step, short)?
            }
            (Property::Scale, ReadOutputs::Scales(v)) => {
                n.scales = track(times, v.map(glam::Vec3::from).collect(), step, short)?
            }
            (p, _) => {
                return Err(format!(
                    "{name}: animation {label} animates {p:?}: only translation, rotation and scale are supported"
                ));
            }
        }
    }
    if duration <= 0.0 {
        return Err(format!("{name}: animation {label} lasts no time"));
    }
    let stride_m = a
        .extras()
        .as_ref()
        .and_then(|x| serde_json::from_str::<serde_json::Value>(x.get()).ok())
        .and_then(|v| v.get("stride_m").and_then(serde_json::Value::as_f64))
        .filter(|s| s.is_finite() && *s > 0.0)
        .map(|s| s as f32);
    Ok(crate::animation::Animation { duration_s: duration, stride_m, nodes, frame: crate::animation::z_up() })
}

/// A mesh of the shipped asset library ([`crate::assets`]) from its glTF bytes, centred on
/// its bounding box as a loaded mesh is.
pub(crate) fn asset_mesh(name: &str, bytes: &[u8]) -> Result<crate::TriMesh, String> {
    let fail = |e: gltf::Error| format!("asset {name}: {e}");
    let gltf::Gltf { document, blob } = gltf::Gltf::from_slice(bytes).map_err(fail)?;
    let buffers = gltf::import_buffers(&document, None, blob).map_err(fail)?;
    Ok(centred(gltf_triangles(&document, &buffers, name)?, 1.0))
}

/// A mesh's triangles scaled by `scale` and centred on their bounding box, with its half
/// extents (its animation's frame scaled and centred with it).
fn centred(t: Triangles, scale: f32) -> crate::TriMesh {
    let Triangles { mut vertices, triangles, colors, animation } = t;
    vertices.iter_mut().flatten().for_each(|v| *v *= scale);
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for v in &vertices {
        for k in 0..3 {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    let centre = [0, 1, 2].map(|k| (lo[k] + hi[k]) / 2.0);
    for v in &mut vertices {
        for k in 0..3 {
            v[k] -= centre[k];
        }
    }
    let half_extents = [0, 1, 2].map(|k| ((hi[k] - lo[k]) / 2.0) as f64);
    let animation = animation.map(|a| crate::animation::Animation {
        frame: glam::Affine3A::from_translation(-glam::Vec3::from(centre))
            * glam::Affine3A::from_scale(glam::Vec3::splat(scale))
            * a.frame,
        ..a
    });
    crate::TriMesh { vertices, triangles, colors, half_extents, animation }
}

/// Loads the mesh file of every mesh obstacle (relative to the file that names it; glTF or
/// OBJ by its extension), scaled and centred on its bounding box, and stores the resolved path.
fn load_meshes(scene: &mut Scene, sources: &[Source]) -> Result<(), SceneError> {
    for (i, o) in scene.obstacles.iter_mut().enumerate() {
        let (Some(name), crate::ShapeKind::Mesh) = (&o.mesh, o.shape) else { continue };
        let (src, local) = source_of(sources, i).expect("every obstacle comes from a file");
        let at = span_of(&src.sampled, &[Seg::Key("obstacle"), Seg::Index(local), Seg::Key("mesh")]).map(|(s, _)| s);
        let path = src.file.parent().unwrap_or(Path::new("")).join(name);
        let fail = |why: String| src.error(at.clone(), format!("obstacle[{i}].mesh: {why}"));
        let gltf = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("gltf") || e.eq_ignore_ascii_case("glb"));
        let t = if gltf { read_gltf(&path) } else { read_obj(&path) }.map_err(fail)?;
        let scale = o.scale.filter(|s| *s > 0.0).unwrap_or(1.0) as f32;
        if t.triangles.is_empty() || t.vertices.iter().flatten().any(|v| !(v * scale).is_finite()) {
            return Err(fail(format!("{} has no triangles (or non-finite coordinates)", path.display())));
        }
        let mesh = centred(t, scale);
        // A moving animated mesh's collider is rebuilt every physics step: a decomposition is
        // far too slow for that.
        if mesh.animation.is_some() && o.is_moving() && o.collider == Some(crate::MeshCollider::ConvexDecomposition) {
            let at =
                span_of(&src.sampled, &[Seg::Key("obstacle"), Seg::Index(local), Seg::Key("collider")]).map(|(s, _)| s);
            return Err(src.error(
                at,
                format!("obstacle[{i}].collider: {} is animated and this obstacle moves: use `trimesh` or `convex-hull` (its collider follows the pose every physics step)", path.display()),
            ));
        }
        o.trimesh = Some(std::sync::Arc::new(mesh));
        o.mesh = Some(path.display().to_string());
    }
    Ok(())
}

/// Turns a failed check into an error at the file and place that set the offending value.
fn locate(sources: &[Source], inv: &Invalid) -> SceneError {
    let name = path_name(&inv.path);
    let message = format!("{name}: {}", inv.message);
    // An obstacle lives in exactly one file; translate the merged index to that file's.
    if let [Seg::Key("obstacle"), Seg::Index(i), rest @ ..] = inv.path.as_slice()
        && let Some((s, local)) = source_of(sources, *i)
    {
        let mut path = vec![Seg::Key("obstacle"), Seg::Index(local)];
        path.extend_from_slice(rest);
        return s.error(span_of(&s.sampled, &path).map(|(span, _)| span), message);
    }
    // Otherwise: the most-derived file that sets the value itself, else the deepest
    // ancestor in the file being loaded.
    for s in sources.iter().rev() {
        if let Some((span, true)) = span_of(&s.sampled, &inv.path) {
            return s.error(Some(span), message);
        }
    }
    let s = sources.last().expect("the loaded file");
    s.error(span_of(&s.sampled, &inv.path).map(|(span, _)| span), message)
}

/// Byte span of the value at `path`, or of the deepest ancestor present in the file; the
/// flag says whether the whole path was found.
fn span_of(text: &str, path: &[Seg]) -> Option<(Range<usize>, bool)> {
    let root = DeTable::parse(text).ok()?;
    let mut best = None;
    let mut cur: Option<&Spanned<DeValue>> = None;
    for (depth, seg) in path.iter().enumerate() {
        let next = match (seg, cur) {
            (Seg::Key(k), None) => root.get_ref().get(*k),
            (Seg::Index(_), None) => None,
            (Seg::Key(k), Some(v)) => v.get_ref().get(*k),
            (Seg::Index(i), Some(v)) => v.get_ref().get(*i),
        };
        match next {
            Some(v) => {
                best = Some((v.span(), depth + 1 == path.len()));
                cur = Some(v);
            }
            None => break,
        }
    }
    best
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// The line holding `span.start` and a caret line under the span (clipped to that line).
fn caret(text: &str, span: Range<usize>) -> String {
    let start = span.start.min(text.len());
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[start..].find('\n').map_or(text.len(), |i| start + i);
    let line = text[line_start..line_end].trim_end_matches('\r');
    let (n, _) = line_col(text, start);
    let pad = text[line_start..start].chars().count();
    let width = text[start..span.end.clamp(start, line_end)].chars().count().max(1);
    let gutter = " ".repeat(n.to_string().len());
    format!("{n} | {line}\n{gutter} | {}{}", " ".repeat(pad), "^".repeat(width))
}

/// serde's "unknown field `x`, expected one of `a`, `b`" with the nearest known name
/// offered first: "unknown field `sped`; did you mean `speed`?".
fn suggest(message: &str) -> String {
    let message = message.trim();
    // toml's words for a table given to a one-of-several choice (a trigger) with two keys.
    if message.starts_with("wanted exactly 1 element") {
        return "takes exactly one condition: `{ time_s = T }`, `{ robot_within_m = D }` or `{ ttc_below_s = T }`"
            .into();
    }
    let Some(kind) = ["unknown field", "unknown variant"].into_iter().find(|k| message.starts_with(k)) else {
        return message.to_owned();
    };
    let names: Vec<&str> = message.split('`').skip(1).step_by(2).collect();
    let Some((given, known)) = names.split_first() else {
        return message.to_owned();
    };
    let best = known
        .iter()
        .map(|k| (strsim::damerau_levenshtein(given, k), *k))
        .min()
        .filter(|(d, k)| *d <= 2.max(k.len() / 3));
    match best {
        Some((_, k)) => format!("{kind} `{given}`; did you mean `{k}`?"),
        None => message.to_owned(),
    }
}

/// Lets every `"type": "number"` / `"integer"` of a generated schema also be a distribution.
pub(crate) fn allow_distributions(schema: &mut serde_json::Value) {
    use serde_json::{Value, json};
    fn walk(v: &mut Value) {
        match v {
            Value::Object(map) => {
                // `"number"`, or `["number", "null"]` for an optional one.
                let is_number = |t: &Value| matches!(t, Value::String(t) if t == "number" || t == "integer");
                let numeric = match map.get("type") {
                    Some(Value::Array(types)) => types.iter().any(is_number),
                    Some(t) => is_number(t),
                    None => false,
                };
                if numeric {
                    let mut plain = std::mem::take(map);
                    // What the value means stays on the value, for editors' hover text.
                    for k in ["description", "default", "title"] {
                        if let Some(v) = plain.remove(k) {
                            map.insert(k.into(), v);
                        }
                    }
                    map.insert("anyOf".into(), json!([plain, { "$ref": "#/$defs/Distribution" }]));
                } else {
                    map.values_mut().for_each(walk);
                }
            }
            Value::Array(items) => items.iter_mut().for_each(walk),
            _ => {}
        }
    }
    walk(schema);
    let pair = json!({ "type": "array", "items": { "type": "number" }, "minItems": 2, "maxItems": 2 });
    let dist = json!({
        "description": "A random value, sampled from the scene's seed when the file is loaded.",
        "oneOf": [
            { "type": "object", "properties": { "uniform": pair }, "required": ["uniform"], "additionalProperties": false },
            { "type": "object", "properties": { "normal": pair }, "required": ["normal"], "additionalProperties": false },
            { "type": "object", "properties": { "choice": { "type": "array", "minItems": 1 } }, "required": ["choice"], "additionalProperties": false }
        ]
    });
    schema["$defs"]["Distribution"] = dist;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_family_lists_its_distributions_and_loads_with_values_given() {
        let family = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../plans/families/box_ahead.toml");
        let found = Scene::distributions(&family).unwrap();
        let keys: Vec<&str> = found.iter().map(|d| d.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "obstacle[0].size[0]",
                "obstacle[0].size[1]",
                "obstacle[0].size[2]",
                "obstacle[0].at[0]",
                "obstacle[0].at[1]",
                "obstacle[0].yaw_deg",
                "obstacle[0].material.color[0]",
                "obstacle[0].material.texture"
            ]
        );
        assert_eq!(found[3].law, Law::Uniform { lo: 12.0, hi: 20.0, integer: false });
        assert_eq!(found[4].law, Law::Normal { mean: 0.0, sd: 0.1 });
        assert_eq!(found[5].law, Law::Uniform { lo: -30.0, hi: 30.0, integer: true });
        assert_eq!(found[7].law, Law::Choice { items: vec!["\"noise\"".into(), "\"checker\"".into()] });
        assert_eq!((found[3].line, found[3].col, found[3].obstacle), (13, 7, Some(0)));

        let n = Drawn::Number;
        let values = [n(0.5), n(0.7), n(0.9), n(13.25), n(-0.05), n(12.4), n(0.5), Drawn::Item(1)];
        let s = Scene::from_file_drawn(&family, &values).unwrap();
        let o = &s.obstacles[0];
        assert_eq!((o.size, o.at, o.yaw_deg), (Some([0.5, 0.7, 0.9]), [13.25, -0.05], 12.0));
        assert_eq!(s.seed, Scene::from_file(&family).unwrap().seed);
        let few = Scene::from_file_drawn(&family, &values[..7]).unwrap_err();
        assert!(few.to_string().contains("no value given"), "{few}");
        let bad = Scene::from_file_drawn(&family, &[Drawn::Item(0); 8]).unwrap_err();
        assert!(bad.to_string().contains("does not fit"), "{bad}");
    }
}
