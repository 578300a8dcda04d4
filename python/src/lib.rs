//! `parallax._parallax`: the closed loop driven from Python, one camera frame a step.
//!
//! A run goes on a thread of its own through exactly the loop `parallax run` runs
//! (`parallax_sim::Stages::run_controlled`); its controller is a [`Stepper`]: on every
//! processed frame it hands the frame, the detections and the built-in policy's decision to
//! Python and waits for the brake Python chooses (None: the built-in decision). So a run
//! stepped with no brake given is `parallax run`'s run, frame for frame.

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyUntypedArrayMethods};
use parallax_control::{Controller, Latency};
use parallax_scene::Scene;
use parallax_sim::{RunOptions, RunSummary, SegmenterChoice, Stages};
use parallax_types::{
    BlockError, BrakeCommand, BrakeControl, ControlInput, Decision, Detections, RobotState, StereoFrame,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};

/// One processed frame, as Python is shown it: what of the frame an observation holds,
/// copied once out of the loop's buffers (handed to numpy without another copy).
struct Observation {
    time: f64,
    width: usize,
    height: usize,
    left: Vec<u8>,
    right: Vec<u8>,
    depth: Vec<f32>,
    instance: Vec<u16>,
    class: Vec<u8>,
    truth: Vec<bool>,
    robot: RobotState,
    detections: Detections,
    /// The built-in policy's decision on it.
    decision: Decision,
    nearest_in_path: Option<f32>,
}

impl Observation {
    fn of(
        f: &StereoFrame,
        robot: RobotState,
        detections: &Detections,
        decision: Decision,
        near: Option<f32>,
        threshold: f32,
    ) -> Observation {
        Observation {
            time: f.time,
            width: f.intrinsics.width as usize,
            height: f.intrinsics.height as usize,
            left: f.left.rgb.clone(),
            right: f.right.rgb.clone(),
            depth: f.left.depth.clone(),
            instance: f.left.instance.clone(),
            class: f.left.class.clone(),
            truth: f.left.obstacle_truth(threshold),
            robot,
            detections: detections.clone(),
            decision,
            nearest_in_path: near,
        }
    }
}

enum FromLoop {
    Frame(Box<Observation>),
    /// The run ended: its summary (or why it failed) and the stages, for the next run.
    Done(Box<Result<RunSummary, String>>, Box<Stages>),
}

/// The loop's controller while Python steps it.
struct Stepper {
    builtin: Controller,
    to_python: SyncSender<FromLoop>,
    from_python: Receiver<Option<bool>>,
    brakes: Latency,
    threshold: f32,
    name: String,
}

impl BrakeControl for Stepper {
    fn name(&self) -> &str {
        &self.name
    }

    fn decide(&mut self, input: &ControlInput) -> Result<Decision, BlockError> {
        let mut d = self.builtin.decide(input)?;
        let robot = RobotState {
            time: input.time,
            position: input.pose.translation.into(),
            rotation: glam::Quat::from_mat3a(&input.pose.matrix3),
            velocity: glam::Vec3::ZERO,
            speed: input.speed,
            braking: false,
        };
        let near = self.builtin.nearest_in_path(input.pose, input.detections);
        let observation = Observation::of(input.frame, robot, input.detections, d, near, self.threshold);
        let gone = || BlockError::External("the Python side of the run went away".into());
        self.to_python.send(FromLoop::Frame(Box::new(observation))).map_err(|_| gone())?;
        if let Some(brake) = self.from_python.recv().map_err(|_| gone())?
            && brake != d.brake
        {
            // Python's own decision: the built-in's reasons do not apply.
            d = Decision { brake, held: false, cause: None, cause_depth: None, reach: None, closing_speed: None, ..d };
        }
        self.brakes.push(d);
        Ok(d)
    }

    fn command(&mut self, time: f64) -> BrakeCommand {
        self.brakes.command(time)
    }

    fn judged(&self) -> &[parallax_types::Judgement] {
        self.builtin.judged()
    }

    fn reach(&self, speed: f32, closing: f32) -> Option<f32> {
        Some(self.builtin.reach(speed, closing))
    }
}

/// A run in progress.
struct Running {
    to_loop: SyncSender<Option<bool>>,
    from_loop: Receiver<FromLoop>,
    stop: Arc<AtomicBool>,
}

/// A scene in closed loop, stepped from Python one processed camera frame at a time.
#[pyclass(unsendable, module = "parallax._parallax")]
struct Sim {
    path: PathBuf,
    seed: Option<u64>,
    segmenter: Option<SegmenterChoice>,
    record: Option<PathBuf>,
    stages: Option<Box<Stages>>,
    running: Option<Running>,
    last: Option<Py<PyAny>>,
    summary: Option<RunSummary>,
    scene: Option<Scene>,
}

fn runtime(e: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(e.to_string())
}

#[pymethods]
impl Sim {
    #[new]
    #[pyo3(signature = (scene, seed=None, segmenter=None, record=None))]
    fn new(scene: PathBuf, seed: Option<u64>, segmenter: Option<&str>, record: Option<PathBuf>) -> PyResult<Sim> {
        let segmenter = segmenter.map(|s| s.parse::<SegmenterChoice>().map_err(PyValueError::new_err)).transpose()?;
        let mut sim = Sim {
            path: scene,
            seed,
            segmenter,
            record,
            stages: Some(Box::default()),
            running: None,
            last: None,
            summary: None,
            scene: None,
        };
        sim.load(seed)?;
        Ok(sim)
    }

    /// Starts the run again from t = 0 (with `seed`, the scene drawn with that seed; else the
    /// seed given before, else the scene's) and gives the first processed frame's observation.
    #[pyo3(signature = (seed=None))]
    fn reset(&mut self, py: Python<'_>, seed: Option<u64>) -> PyResult<Py<PyAny>> {
        self.abandon(py);
        if seed.is_some() {
            self.seed = seed;
        }
        let scene = self.load(self.seed)?;
        let stop = Arc::new(AtomicBool::new(false));
        let opts = RunOptions {
            record: self.record.clone(),
            segmenter: self.segmenter.clone(),
            stop: Some(stop.clone()),
            ..Default::default()
        };
        let (to_python, from_loop) = sync_channel(1);
        let (to_loop, from_python) = sync_channel(1);
        let builtin = parallax_sim::builtin_controller(&scene);
        let name = format!("python+{}", builtin.name());
        let stepper = Stepper {
            builtin,
            to_python: to_python.clone(),
            from_python,
            brakes: Latency::default(),
            threshold: scene.detector.threshold_m as f32,
            name,
        };
        let mut stages = self.stages.take().unwrap_or_default();
        std::thread::spawn(move || {
            let r = stages.run_controlled(&scene, &opts, Box::new(stepper), |_| {}).map_err(|e| e.to_string());
            let _ = to_python.send(FromLoop::Done(Box::new(r), stages));
        });
        self.running = Some(Running { to_loop, from_loop, stop });
        self.summary = None;
        let (obs, _) = self.next(py)?;
        Ok(obs)
    }

    /// Decides the current frame — `brake` True or False, or None for the built-in policy's
    /// decision — and runs on to the next processed frame: its observation, and whether the
    /// run has ended (then the observation is the last one's and `summary` is set).
    #[pyo3(signature = (brake=None))]
    fn step(&mut self, py: Python<'_>, brake: Option<bool>) -> PyResult<(Py<PyAny>, bool)> {
        let Some(r) = &self.running else {
            return Err(PyRuntimeError::new_err("no run in progress: call reset() first (again after the run ended)"));
        };
        r.to_loop.send(brake).map_err(|_| PyRuntimeError::new_err("the run has ended"))?;
        self.next(py)
    }

    /// The ended run's summary as JSON (what `parallax run` reports), None while it runs.
    fn summary_json(&self) -> Option<String> {
        self.summary.as_ref().map(serde_json_string)
    }

    /// The calibrated rig: width, height, fx, fy, cx, cy, baseline (m).
    fn calibration<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let scene = self.scene.as_ref().expect("loaded");
        calibration(py, &parallax_types::Rig::from_scene(scene))
    }

    /// Ends the run in progress (its recording is finished up to there).
    fn close(&mut self, py: Python<'_>) {
        self.abandon(py);
    }
}

impl Sim {
    fn load(&mut self, seed: Option<u64>) -> PyResult<Scene> {
        let scene = match seed {
            Some(s) => Scene::from_file_seeded(&self.path, s),
            None => Scene::from_file(&self.path),
        }
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
        self.scene = Some(scene.clone());
        Ok(scene)
    }

    /// Waits (the GIL released) for the loop's next frame or its end.
    fn next(&mut self, py: Python<'_>) -> PyResult<(Py<PyAny>, bool)> {
        let r = self.running.take().expect("running");
        let (msg, r) = py.detach(move || (r.from_loop.recv(), r));
        self.running = Some(r);
        match msg {
            Ok(FromLoop::Frame(o)) => {
                let obs = observation(py, *o)?.into_any().unbind();
                self.last = Some(obs.clone_ref(py));
                Ok((obs, false))
            }
            Ok(FromLoop::Done(result, stages)) => {
                self.stages = Some(stages);
                self.running = None;
                let summary = (*result).map_err(runtime)?;
                let failed = summary.error.clone();
                self.summary = Some(summary);
                if let Some(why) = failed {
                    return Err(runtime(why));
                }
                let last = self.last.as_ref().map(|o| o.clone_ref(py)).unwrap_or_else(|| py.None());
                Ok((last, true))
            }
            Err(_) => {
                self.running = None;
                Err(PyRuntimeError::new_err("the run's thread stopped"))
            }
        }
    }

    /// Stops the run in progress at its next frame and waits for it to end.
    fn abandon(&mut self, py: Python<'_>) {
        let Some(mut r) = self.running.take() else { return };
        r.stop.store(true, Ordering::Relaxed);
        loop {
            let _ = r.to_loop.try_send(None);
            let (msg, back) = py.detach(move || (r.from_loop.recv(), r));
            r = back;
            match msg {
                Ok(FromLoop::Frame(_)) => continue,
                Ok(FromLoop::Done(_, stages)) => {
                    self.stages = Some(stages);
                    break;
                }
                Err(_) => break,
            }
        }
    }
}

fn serde_json_string(s: &RunSummary) -> String {
    serde_json::to_string(s).expect("summaries serialise")
}

fn calibration<'py>(py: Python<'py>, rig: &parallax_types::Rig) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let k = rig.intrinsics;
    d.set_item("width", k.width)?;
    d.set_item("height", k.height)?;
    d.set_item("fx", k.fx)?;
    d.set_item("fy", k.fy)?;
    d.set_item("cx", k.cx)?;
    d.set_item("cy", k.cy)?;
    d.set_item("baseline", rig.baseline)?;
    Ok(d)
}

fn observation<'py>(py: Python<'py>, mut o: Observation) -> PyResult<Bound<'py, PyDict>> {
    let (w, h) = (o.width, o.height);
    let shape = |e: numpy::ndarray::ShapeError| runtime(e);
    let d = PyDict::new(py);
    d.set_item("time", o.time)?;
    d.set_item("speed", o.robot.speed)?;
    d.set_item("position", Array1::from(o.robot.position.to_array().to_vec()).into_pyarray(py))?;
    let forward = o.robot.rotation * glam::Vec3::X;
    d.set_item("yaw", forward.y.atan2(forward.x))?;
    d.set_item("left", Array3::from_shape_vec((h, w, 3), o.left).map_err(shape)?.into_pyarray(py))?;
    d.set_item("right", Array3::from_shape_vec((h, w, 3), o.right).map_err(shape)?.into_pyarray(py))?;
    d.set_item("depth", Array2::from_shape_vec((h, w), o.depth).map_err(shape)?.into_pyarray(py))?;
    d.set_item("instance", Array2::from_shape_vec((h, w), o.instance).map_err(shape)?.into_pyarray(py))?;
    d.set_item("class", Array2::from_shape_vec((h, w), o.class).map_err(shape)?.into_pyarray(py))?;
    d.set_item("obstacle_truth", Array2::from_shape_vec((h, w), o.truth).map_err(shape)?.into_pyarray(py))?;
    let mask = std::mem::take(&mut o.detections.mask.data);
    d.set_item("mask", Array2::from_shape_vec((h, w), mask).map_err(shape)?.into_pyarray(py))?;
    let objects = objects(py, &o.detections)?;
    d.set_item("objects", objects)?;
    d.set_item("nearest_in_path_m", o.nearest_in_path)?;
    d.set_item("builtin_brake", o.decision.brake)?;
    Ok(d)
}

/// The detector's objects as dicts: label, class, area, depth, obstacle, closing_speed.
fn objects<'py>(py: Python<'py>, d: &Detections) -> PyResult<Bound<'py, pyo3::types::PyList>> {
    let objects = pyo3::types::PyList::empty(py);
    for ob in &d.objects {
        let x = PyDict::new(py);
        x.set_item("label", ob.label)?;
        x.set_item("class", ob.class)?;
        x.set_item("area", ob.area)?;
        x.set_item("depth", ob.depth)?;
        x.set_item("obstacle", ob.obstacle)?;
        x.set_item("closing_speed", ob.closing_speed)?;
        objects.append(x)?;
    }
    Ok(objects)
}

/// Runs `scene` to its end as `parallax run` does, on the built-in stack (no stepping): its
/// summary as JSON. `record`: the MCAP recording's path.
#[pyfunction]
#[pyo3(signature = (scene, seed=None, segmenter=None, record=None))]
fn run(
    py: Python<'_>,
    scene: PathBuf,
    seed: Option<u64>,
    segmenter: Option<&str>,
    record: Option<PathBuf>,
) -> PyResult<String> {
    let segmenter = segmenter.map(|s| s.parse::<SegmenterChoice>().map_err(PyValueError::new_err)).transpose()?;
    let scene = match seed {
        Some(s) => Scene::from_file_seeded(&scene, s),
        None => Scene::from_file(&scene),
    }
    .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let opts = RunOptions { record, segmenter, ..Default::default() };
    let summary = py.detach(move || parallax_sim::run(&scene, &opts, |_| {})).map_err(runtime)?;
    Ok(serde_json_string(&summary))
}

/// The robustness of the requirement `formula` (`[expect] require`'s language) on a run's
/// `trace` (a summary's `trace`, as JSON): Parallax's own evaluation, for checking it.
#[pyfunction]
fn robustness(formula: &str, trace: &str) -> PyResult<f64> {
    let f: parallax_scene::stl::Formula = formula
        .parse()
        .map_err(|e: parallax_scene::stl::ParseError| PyValueError::new_err(format!("{} (at {})", e.message, e.at)))?;
    let trace: parallax_scene::stl::Trace =
        serde_json::from_str(trace).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(f.robustness(&trace))
}

/// The paper's detector of `scene` (its settings, its calibrated rig) on one rectified RGB
/// pair: `(mask, objects)` as in an observation. `segmenter`: as for `Sim`; the GT segmenter
/// reads `instance` and `klass` (the observation's ground truth), which it then needs.
#[pyfunction]
#[pyo3(signature = (scene, left, right, segmenter=None, instance=None, klass=None, speed=0.0))]
#[allow(clippy::too_many_arguments)]
fn detect<'py>(
    py: Python<'py>,
    scene: PathBuf,
    left: numpy::PyReadonlyArray3<'py, u8>,
    right: numpy::PyReadonlyArray3<'py, u8>,
    segmenter: Option<&str>,
    instance: Option<numpy::PyReadonlyArray2<'py, u16>>,
    klass: Option<numpy::PyReadonlyArray2<'py, u8>>,
    speed: f32,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, pyo3::types::PyList>)> {
    use parallax_types::Perceiver;
    let scene = Scene::from_file(&scene).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let rig = parallax_types::Rig::from_scene(&scene);
    let (w, h) = (rig.intrinsics.width as usize, rig.intrinsics.height as usize);
    let mut frame = StereoFrame::new(&rig);
    for (image, array, name) in [(&mut frame.left, &left, "left"), (&mut frame.right, &right, "right")] {
        if array.shape() != [h, w, 3] {
            return Err(PyValueError::new_err(format!(
                "{name}: shape {:?}, the scene's rig is ({h}, {w}, 3)",
                array.shape()
            )));
        }
        image.rgb = array.as_slice().map_err(runtime)?.to_vec();
        image.grey = image.rgb.chunks_exact(3).map(parallax_types::luma).collect();
    }
    if let Some(i) = &instance {
        frame.left.instance = i.as_slice().map_err(runtime)?.to_vec();
    }
    if let Some(c) = &klass {
        frame.left.class = c.as_slice().map_err(runtime)?.to_vec();
    }
    let opts = RunOptions {
        segmenter: segmenter.map(|s| s.parse::<SegmenterChoice>().map_err(PyValueError::new_err)).transpose()?,
        ..Default::default()
    };
    let choice = opts.segmenter_for(&scene).map_err(runtime)?;
    if choice == SegmenterChoice::Gt && (instance.is_none() || klass.is_none()) {
        return Err(PyValueError::new_err("the gt segmenter reads the ground truth: give instance= and klass="));
    }
    let mut seg = choice.build().map_err(runtime)?;
    let p = parallax_sim::Perception::new(&scene, seg.as_mut()).perceive(&frame, speed).map_err(runtime)?;
    let found = objects(py, &p.detections)?;
    let mask = Array2::from_shape_vec((h, w), p.detections.mask.data).map_err(runtime)?.into_pyarray(py).into_any();
    Ok((mask, found))
}

#[pymodule]
fn _parallax(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Sim>()?;
    m.add_function(wrap_pyfunction!(detect, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(robustness, m)?)?;
    m.add("SIGNALS", parallax_scene::stl::SIGNALS.iter().map(|(n, _)| *n).collect::<Vec<_>>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
