//! # parallax-bench — `parallax bench`
//!
//! Measures, on this machine, what each stage and the whole loop cost: the renderer, the
//! detector's stages (segmentation — the oracle and both shipped models —, gathering, stereo,
//! scoring), the dense baseline, recording, the external protocol, a Python step, the closed
//! loop (pipelined and sequential, with and without recording and pictures) and a plan's
//! throughput; medians, CPU time beside wall time, ratios measured side by side in one run.
//! Writes its figures as lines to the writer it is given; the scene and plan it times are
//! the repository's (found from any directory).
//!
//! Must not: assert a speed (a benchmark reports; tests decide nothing by wall-clock time).

use anyhow::Context;
use parallax_detect::{Detector, GtSegmenter};
use parallax_render::{Backend, Renderer};
use parallax_scene::Scene;
use parallax_sim::{RunOptions, SegmenterChoice};
use parallax_types::Segmenter;
use parallax_types::{Rig, RigModel, StereoFrame};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Twenty obstacles, all in view and none hidden: four rows from 3 to 7.5 m, each row raised
/// above the sight lines over the one in front, five across.
fn twenty_objects() -> String {
    let mut s = String::from("name = \"bench-20\"\nduration_s = 4.0\n[robot]\nspeed = 0.0\n");
    let rows = [(3.0, 0.0), (4.5, 0.45), (6.0, 1.05), (7.5, 1.75)];
    for (r, (x, elevation)) in rows.iter().enumerate() {
        for c in 0..5 {
            let y = (c as f64 - 2.0) * 0.22 * x;
            let shape = match (r + c) % 3 {
                0 => "shape = \"box\"\nsize = [0.35, 0.35, 0.4]",
                1 => "shape = \"cylinder\"\nradius = 0.17\nheight = 0.4",
                _ => "shape = \"sphere\"\nradius = 0.2",
            };
            s += &format!("[[obstacle]]\n{shape}\nat = [{x}, {y}]\nelevation = {elevation}\n");
        }
    }
    s
}

/// A file of the repository this was built from, wherever the bench is run from.
fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(path)
}

fn median(mut v: Vec<f64>) -> f64 {
    parallax_sim::median(&mut v)
}

/// Median wall-clock seconds of `f` over `n` calls (after one warm-up call).
fn time(n: usize, f: impl FnMut()) -> f64 {
    time_cpu(n, f).0
}

/// Median wall-clock seconds of `f` over `n` calls, and the process's mean CPU seconds per
/// call (every thread: llvmpipe's and ONNX Runtime's included) — on 2 cores the loop's budget.
fn time_cpu(n: usize, mut f: impl FnMut()) -> (f64, f64) {
    f(); // warm-up: shader compilation, first allocations
    let cpu0 = cpu_seconds();
    let wall = median(
        (0..n)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .collect(),
    );
    (wall, (cpu_seconds() - cpu0) / n as f64)
}

/// User + system CPU seconds of this process so far.
fn cpu_seconds() -> f64 {
    #[cfg(unix)]
    {
        // SAFETY: `rusage` is plain data (all-zero is a valid value), getrusage only writes
        // into the one we own, and RUSAGE_SELF is always a valid target.
        let usage = unsafe {
            let mut u: libc::rusage = std::mem::zeroed();
            (libc::getrusage(libc::RUSAGE_SELF, &mut u) == 0).then_some(u)
        };
        if let Some(u) = usage {
            let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
            return s(u.ru_utime) + s(u.ru_stime);
        }
    }
    f64::NAN
}

/// A part of the bench (`parallax bench --only NAME`): the figures of one kind of cost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Section {
    /// Render + readback, the detector's stages, scoring and the dense baseline.
    Stages,
    /// Both shipped learned segmenters, whole and in parts.
    Segmentation,
    /// Lenses, rolling shutter, exposure and eye skew beside the ideal rig.
    RealCameras,
    /// Writing a frame to MCAP.
    Recording,
    /// The external detector protocol.
    Protocol,
    /// A Python detector's step.
    Python,
    /// The closed loop, pipelined and sequential.
    Loop,
    /// A plan's runs per hour.
    Throughput,
}

impl Section {
    const ALL: [(&str, Section); 8] = [
        ("stages", Section::Stages),
        ("segmentation", Section::Segmentation),
        ("real-cameras", Section::RealCameras),
        ("recording", Section::Recording),
        ("protocol", Section::Protocol),
        ("python", Section::Python),
        ("loop", Section::Loop),
        ("throughput", Section::Throughput),
    ];
}

impl std::str::FromStr for Section {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Section::ALL.iter().find(|(name, _)| *name == s).map(|&(_, v)| v).ok_or_else(|| {
            let names: Vec<_> = Section::ALL.iter().map(|(n, _)| *n).collect();
            format!("unknown bench section `{s}`: use one of {}", names.join(", "))
        })
    }
}

/// Every section's figures, or only those of `only` (none: all).
pub fn run(frames: usize, backend: Backend, only: &[Section], out: &mut dyn Write) -> anyhow::Result<()> {
    let wanted = |s: Section| only.is_empty() || only.contains(&s);
    let scene = Scene::from_str_named(&twenty_objects(), Path::new("<bench>")).map_err(anyhow::Error::msg)?;
    let rig = Rig::from_scene(&scene);
    let mut renderer = Renderer::new(rig.intrinsics.width, rig.intrinsics.height, backend)?;
    let world = parallax_world::World::new(&scene);
    let items = parallax_sim::draw_items(&scene, &world);
    let robot = world.robot();
    let mut frame = StereoFrame::new(&rig);
    writeln!(
        out,
        "renderer: {}; {} x {} stereo pair, {} frames per figure (medians)",
        renderer.adapter(),
        rig.intrinsics.width,
        rig.intrinsics.height,
        frames
    )?;
    renderer.render(&RigModel::exact(rig), &scene.light, robot.position, robot.rotation, &items, &mut frame);
    let seg = GtSegmenter.segment(&frame)?;
    let mut detector = Detector::new(scene.detector.clone());
    let twenty = Twenty { scene, rig, items, robot, frame, seg };
    let (scene, frame) = (&twenty.scene, &twenty.frame);
    if wanted(Section::Stages) {
        stages(&twenty, &mut renderer, &mut detector, frames, out)?;
    }
    if wanted(Section::Segmentation) {
        segmentation(frame, &mut detector, frames, out)?;
    }
    if wanted(Section::RealCameras) {
        real_cameras(frames, backend, out)?;
    }
    if wanted(Section::Recording) {
        recording(&twenty, &mut detector, frames, out)?;
    }
    if wanted(Section::Protocol) {
        protocol(scene, frame, frames, out)?;
    }
    if wanted(Section::Python) {
        python_step(out)?;
    }
    if wanted(Section::Loop) {
        closed_loop(frames, backend, out)?;
    }
    if wanted(Section::Throughput) {
        throughput(backend, out)?;
    }
    Ok(())
}

/// The 20-object scene ([`twenty_objects`]) as the sections time it: what is drawn, from
/// where, its first frame and that frame's ground-truth segmentation.
struct Twenty {
    scene: Scene,
    rig: Rig,
    items: Vec<parallax_render::DrawItem>,
    robot: parallax_types::RobotState,
    frame: StereoFrame,
    seg: parallax_types::Segmentation,
}

/// Render + readback, the detector's stages on the 20-object frame, scoring, the dense baseline.
fn stages(
    twenty: &Twenty,
    renderer: &mut Renderer,
    detector: &mut Detector,
    frames: usize,
    out: &mut dyn Write,
) -> anyhow::Result<()> {
    let Twenty { scene, rig, items, robot, frame, seg } = twenty;
    let mut scratch = frame.clone();
    let (render, render_cpu) = time_cpu(frames, || {
        renderer.render(&RigModel::exact(*rig), &scene.light, robot.position, robot.rotation, items, &mut scratch)
    });
    writeln!(
        out,
        "render + readback per stereo pair   {:8.3} ms   (target <= 8 ms); CPU {:.1} ms",
        render * 1e3,
        render_cpu * 1e3
    )?;
    // The same frame under a sun that casts shadows, and beneath a gradient sky.
    let shadows = parallax_scene::Light { shadows: true, ..scene.light.clone() };
    let sky = parallax_scene::Light { sky_zenith: [0.3, 0.5, 0.85], ..scene.light.clone() };
    // And with every procedural-noise material baked instead (asphalt, the same colours): the
    // noise stays selectable, so the two are timed side by side.
    let baked: Vec<_> = items
        .iter()
        .map(|i| {
            let mut i = i.clone();
            if i.material.texture == parallax_scene::Texture::Noise {
                i.material.texture = parallax_scene::Texture::Asphalt;
                i.material.scale = 2.0;
            }
            i
        })
        .collect();
    for (name, light, items) in [
        ("with shadows", &shadows, items),
        ("with a sky gradient", &sky, items),
        ("with baked materials", &scene.light, &baked),
        ("with shadows and baked materials", &shadows, &baked),
    ] {
        let lit = time(frames, || {
            renderer.render(&RigModel::exact(*rig), light, robot.position, robot.rotation, items, &mut scratch)
        });
        writeln!(out, "  {name:32} {:8.3} ms   ({:.2}x)", lit * 1e3, lit / render)?;
    }

    let gathered = detector.gather(seg);
    let segment = time(frames, || {
        std::hint::black_box(GtSegmenter.segment(frame).expect("the oracle does not fail"));
    });
    let gather = time(frames, || {
        std::hint::black_box(detector.gather(seg));
    });
    let stereo = time(frames * 5, || {
        std::hint::black_box(detector.measure(frame, seg, &gathered));
    });
    let whole = time(frames, || {
        std::hint::black_box(detector.detect(frame, seg));
    });
    let objects = detector.measure(frame, seg, &gathered);
    let valid = objects.iter().flat_map(|o| o.keypoints).filter(|k| k.disparity.is_ok()).count();
    writeln!(
        out,
        "stereo stage ({} objects, {} of {} keypoints valid) {:8.1} us   (target <= 100 us)",
        objects.len(),
        valid,
        objects.len() * 5,
        stereo * 1e6
    )?;
    writeln!(out, "  object gathering (label pass)     {:8.1} us", gather * 1e6)?;
    // What the loop scores on every frame against the truth (the evidence block's per-pixel work).
    let dets = detector.detect(frame, seg);
    let mut truth = vec![];
    let scoring = time(frames, || {
        frame.left.obstacle_truth_into(scene.detector.threshold_m as f32, &mut truth);
        let mut pixels = parallax_detect::PrecisionRecall::default();
        pixels.add(&dets.mask.data, &truth);
        let mut objects = parallax_detect::ObjectRecall::default();
        objects.add(&dets.mask.data, &truth, &frame.left.instance, scene.detector.min_area_px);
        std::hint::black_box((pixels, objects));
    });
    writeln!(out, "  scoring a frame against the truth (mask, pixels, objects) {:8.1} us", scoring * 1e6)?;
    writeln!(out, "  GT segmentation                   {:8.1} us", segment * 1e6)?;
    writeln!(out, "  whole detector after segmentation {:8.1} us", whole * 1e6)?;

    // The paper's "existing method" on the same frame: dense matching over the whole image.
    use parallax_detect::dense::{DenseConfig, disparity_map, obstacle_mask};
    use parallax_detect::stereo::Grey;
    let (w, h) = (rig.intrinsics.width as usize, rig.intrinsics.height as usize);
    let cfg = DenseConfig::default();
    let dense = time(frames.div_ceil(10).max(3), || {
        let disp = disparity_map(
            Grey { data: &frame.left.grey, width: w, height: h },
            Grey { data: &frame.right.grey, width: w, height: h },
            &cfg,
        );
        std::hint::black_box(obstacle_mask(
            &disp,
            rig.intrinsics.fx,
            rig.baseline,
            0.0,
            scene.detector.threshold_m as f32,
        ));
    });
    writeln!(
        out,
        "dense baseline ({}x{}, window {}, {} disparities, {} threads) {:8.2} ms = {:.0}x the object-level stereo stage",
        w,
        h,
        cfg.window,
        cfg.max_disparity,
        rayon::current_num_threads(),
        dense * 1e3,
        dense / stereo
    )?;

    Ok(())
}

/// The learned segmenter on the 20-object frame: both shipped models, whole and in parts.
fn segmentation(
    frame: &StereoFrame,
    detector: &mut Detector,
    frames: usize,
    out: &mut dyn Write,
) -> anyhow::Result<()> {
    use parallax_panoptic::{LearnedSegmenter, Shipped};
    for (name, which) in [("float", Shipped::Float), ("int8", Shipped::Int8)] {
        for threads in [1, 2] {
            let mut net = LearnedSegmenter::shipped(which, threads, Default::default())?;
            let (whole, cpu) = time_cpu(frames, || {
                std::hint::black_box(net.segment(frame).expect("inference runs"));
            });
            writeln!(
                out,
                "learned segmentation, {name} model, {threads} thread(s), incl. pre/post {:6.2} ms   (target <= 10 ms); CPU {:.1} ms",
                whole * 1e3,
                cpu * 1e3
            )?;
            if (which, threads) == (Shipped::Float, 2) {
                let mut parts = vec![];
                time(frames, || parts.push(net.profile(frame).expect("inference runs").1));
                let part = |f: fn(&parallax_panoptic::Profile) -> f64| median(parts.iter().map(f).collect()) * 1e3;
                writeln!(
                    out,
                    "  of which pre-processing {:.2} ms, inference {:.2} ms, post-processing + upsampling {:.2} ms",
                    part(|p| p.pre_s),
                    part(|p| p.inference_s),
                    part(|p| p.post_s)
                )?;
                let whole = time(frames, || {
                    let seg = net.segment(frame).expect("inference runs");
                    std::hint::black_box(detector.detect(frame, &seg));
                });
                let seg = net.segment(frame)?;
                writeln!(
                    out,
                    "whole detector, learned (float, 2 threads)  {:6.2} ms   (target <= 25 ms); {} objects found",
                    whole * 1e3,
                    detector.gather(&seg).len()
                )?;
            }
        }
    }
    Ok(())
}

/// The rig as real cameras are, on the 20-object scene, side by side with the ideal rig: a
/// frame's render and the detector (rectification, learned float segmentation at 2 threads,
/// stereo) for lenses with distortion, in turns of a few frames with the ideal rig (so that
/// both see the machine's same moments); what a rolling shutter, an exposure and eye
/// skew cost the render (they multiply renders: [`parallax_render::exposure::renders`]).
fn real_cameras(frames: usize, backend: Backend, out: &mut dyn Write) -> anyhow::Result<()> {
    use parallax_detect::rectify::Rectify;
    use parallax_panoptic::{LearnedSegmenter, Shipped};
    let mut net = LearnedSegmenter::shipped(Shipped::Float, 2, Default::default())?;
    let camera = |sensor: &str| -> anyhow::Result<Scene> {
        let text = format!("{}\n[sensor]\n{sensor}\n", twenty_objects());
        Scene::from_str_named(&text, Path::new("<bench>")).map_err(anyhow::Error::msg)
    };
    /// A camera with its own renderer (a lens renders through larger targets), frame and
    /// rectifier: its maps are built once, as in the loop.
    struct Camera {
        scene: Scene,
        rigs: RigModel,
        renderer: Renderer,
        raw: StereoFrame,
        rectify: Rectify,
    }
    let open = |scene: Scene| -> anyhow::Result<Camera> {
        let rigs = RigModel::of(&scene);
        let k = rigs.calibrated.intrinsics;
        let mut renderer = Renderer::new(k.width, k.height, backend)?;
        // As the loop's camera: the right eye's truth is not read back.
        renderer.read_right_truth(false);
        Ok(Camera { raw: StereoFrame::new(&rigs.calibrated), scene, rigs, renderer, rectify: Rectify::default() })
    };
    let mut ideal = open(camera("")?)?;
    let mut detector = Detector::new(ideal.scene.detector.clone());
    let world = parallax_world::World::new(&ideal.scene);
    // One frame through the camera: its render, and with `detect` its rectification and the
    // detector on it (s).
    let mut frame_of = |c: &mut Camera, detect: bool| -> [f64; 3] {
        let t = Instant::now();
        parallax_sim::shoot(&c.scene, &mut c.renderer, &c.rigs, &world, &mut c.raw);
        let render = t.elapsed().as_secs_f64();
        if !detect {
            return [render, 0.0, 0.0];
        }
        let t = Instant::now();
        c.rectify.apply(&mut c.raw);
        let rectify = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let seg = net.segment(&c.raw).expect("inference runs");
        std::hint::black_box(detector.detect(&c.raw, &seg));
        [render, rectify, t.elapsed().as_secs_f64()]
    };
    // Medians of `frames` frames of the camera and of the ideal rig, taken in turns of
    // `TURN` frames each (after a warm-up frame: each turn is a loop's steady state, and the
    // turns see the machine's same moments).
    const TURN: usize = 5;
    let mut beside_ideal = |c: &mut Camera, detect: bool| -> ([f64; 3], [f64; 3]) {
        let (mut ideal_times, mut times) = (vec![], vec![]);
        for _ in 0..frames.div_ceil(TURN) {
            for (camera, out) in [(&mut ideal, &mut ideal_times), (&mut *c, &mut times)] {
                frame_of(camera, detect);
                out.extend((0..TURN).map(|_| frame_of(camera, detect)));
            }
        }
        let medians = |v: &[[f64; 3]]| [0, 1, 2].map(|i| median(v.iter().map(|t| t[i]).collect()));
        (medians(&ideal_times), medians(&times))
    };
    writeln!(out, "real cameras, each beside the ideal rig (render + detector: learned float, 2 threads):")?;
    for (name, sensor) in [
        ("distortion k1 = -0.3", "distortion = [-0.3, 0.0, 0.0, 0.0, 0.0]"),
        ("distortion k1 = -0.3, k2 = 0.1", "distortion = [-0.3, 0.1, 0.0, 0.0, 0.0]"),
        (
            "distortion + eye rotation 0.5 deg",
            "distortion = [-0.3, 0.1, 0.0, 0.0, 0.0]\neye_rotation_deg = [0.0, 0.5, 0.0]",
        ),
        ("fisheye", "distortion_model = \"fisheye\"\ndistortion = [0.05, 0.01, 0.0, 0.0]"),
    ] {
        let (ideal, [render, rectify, detect]) = beside_ideal(&mut open(camera(sensor)?)?, true);
        let (ideal, total) = (ideal[0] + ideal[2], render + rectify + detect);
        writeln!(
            out,
            "  {name:34} render {:6.2} ms + rectify {:5.2} ms + detector {:6.2} ms = {:6.2} ms; ideal {:6.2} ms; {:.2}x   (target <= 1.3x)",
            render * 1e3,
            rectify * 1e3,
            detect * 1e3,
            total * 1e3,
            ideal * 1e3,
            total / ideal
        )?;
    }
    for (name, sensor) in [
        ("rolling shutter 30 ms", "readout_s = 0.03"),
        ("exposure 5 ms", "shutter_s = 0.005"),
        ("exposure 20 ms", "shutter_s = 0.02"),
        ("eye skew 1 ms", "eye_skew_s = 0.001"),
    ] {
        let mut c = open(camera(sensor)?)?;
        let ([ideal, ..], [render, ..]) = beside_ideal(&mut c, false);
        let renders = parallax_render::exposure::renders(&c.scene.sensor, c.rigs.calibrated.intrinsics.height);
        writeln!(
            out,
            "  {name:34} render {:7.2} ms = {:.1}x the ideal rig's {ideal:.2} ms ({renders} renders a frame)",
            render * 1e3,
            render / ideal,
            ideal = ideal * 1e3
        )?;
    }
    Ok(())
}

/// Writing one frame of the 20-object scene to an MCAP (encode + compress), and its size.
fn recording(twenty: &Twenty, detector: &mut Detector, frames: usize, out: &mut dyn Write) -> anyhow::Result<()> {
    let Twenty { scene, rig, frame, seg, .. } = twenty;
    use parallax_record::{DetectorReport, FrameRecord, Recorder};
    let path = std::env::temp_dir().join(format!("parallax-bench-rec-{}.mcap", std::process::id()));
    let mut rec = Recorder::create(&path, scene, rig)?;
    let world = parallax_world::World::new(scene);
    let detections = detector.detect(frame, seg);
    let decision = parallax_types::Decision {
        time: 0.0,
        effective: 0.25,
        brake: false,
        held: false,
        cause: None,
        cause_depth: None,
        reach: None,
        closing_speed: None,
    };
    let robot = world.robot();
    let poses = world.obstacles();
    let record = FrameRecord {
        frame,
        robot: &robot,
        clearance: world.clearance(),
        obstacles: &poses,
        detections: &detections,
        report: DetectorReport { segmenter: "gt", segment_s: 0.0, stereo_s: 0.0 },
        decision: &decision,
    };
    let (per_frame, cpu) = time_cpu(frames, || rec.frame(&record).expect("writes"));
    let written = rec.finish(Default::default())?;
    let bytes = std::fs::metadata(&written)?.len() as f64 / (frames + 1) as f64;
    let _ = std::fs::remove_file(&written);
    writeln!(
        out,
        "recording a frame (all topics, encode + zstd), on its own thread {:6.2} ms (CPU {:.1} ms); {:.2} MB per frame = {:.1} MB per second at {} Hz",
        per_frame * 1e3,
        cpu * 1e3,
        bytes / 1e6,
        bytes / 1e6 * scene.rig.rate_hz as f64,
        scene.rig.rate_hz
    )?;
    Ok(())
}

/// The closed loop as `parallax run` runs it: the headline scene held still (the box stays
/// in view at 11.7 m, nothing ends the run) for 5 s at 20 Hz, pipelined and sequential side by
/// side.
fn closed_loop(frames: usize, backend: Backend, out: &mut dyn Write) -> anyhow::Result<()> {
    let loop_scene =
        Scene::from_file(repo("scenes/box_ahead_10ms.toml")).context("bench needs scenes/box_ahead_10ms.toml")?;
    let mut long = loop_scene.clone();
    long.robot.speed = 0.0;
    long.duration_s = (frames.min(100) as f64 / long.rig.rate_hz as f64).max(1.0);
    let tmp = std::env::temp_dir().join(format!("parallax-bench-{}.mcap", std::process::id()));
    let choice = |s: &str| -> SegmenterChoice { s.parse().expect("a known segmenter") };
    let mut stages = parallax_sim::Stages::default();
    writeln!(
        out,
        "closed loop, {:.0} s at {} Hz, {}x{} (`parallax run`; targets: >= 3x real time, recording <= 2 ms of the loop a frame):",
        long.duration_s, long.rig.rate_hz, long.rig.width, long.rig.height
    )?;
    for (label, record, segmenter, sequential, pictured) in [
        ("learned (float), full MCAP recording", true, "learned-float", false, false),
        ("  the same, sequential", true, "learned-float", true, false),
        ("learned (int8), full MCAP recording", true, "learned-int8", false, false),
        ("  the same, sequential", true, "learned-int8", true, false),
        ("learned (float), no recording", false, "learned-float", false, false),
        ("GT segmenter, full MCAP recording", true, "gt", false, false),
        ("GT segmenter, no recording", false, "gt", false, false),
        ("  the same, keeping pictures (`eval`)", false, "gt", false, true),
    ] {
        let opts = RunOptions {
            record: record.then(|| tmp.clone()),
            backend,
            segmenter: Some(choice(segmenter)),
            sequential,
            ..Default::default()
        };
        let mut run = || -> anyhow::Result<parallax_sim::RunSummary> {
            Ok(match pictured {
                true => stages.run_pictured(&long, &opts, |_| {})?.0,
                false => stages.run(&long, &opts, |_| {})?,
            })
        };
        run()?; // warm-up: shaders, model
        let s = run()?;
        let size = s.recording_bytes.map_or(String::new(), |b| {
            format!(
                "; {:.1} MB/s of run, loop paid {:.2} ms a frame for it",
                b as f64 / 1e6 / s.sim_time_s,
                s.median.record_s * 1e3
            )
        });
        writeln!(
            out,
            "  {label:40} {:6.1} frames/s = {:5.2}x real time; render {:.1} ms, segmentation {:.1} ms{size}",
            s.frames as f64 / s.wall_time_s,
            s.realtime_factor,
            s.median.render_s * 1e3,
            s.median.segment_s * 1e3,
        )?;
        let _ = std::fs::remove_file(&tmp);
    }
    Ok(())
}

/// What the external-process protocol (`docs/protocol.md`) costs a frame: the frame's pair out
/// (grey, as the client asks) and its answer back, with the smallest client there is
/// (`examples/clients/null_detector.c`, compiled here with `cc`; it answers "nothing seen").
fn protocol(scene: &Scene, frame: &StereoFrame, frames: usize, out: &mut dyn Write) -> anyhow::Result<()> {
    use parallax_types::Perceiver;
    let dir = std::env::temp_dir().join(format!("parallax-bench-client-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let (src, exe) = (dir.join("null_detector.c"), dir.join("null_detector"));
    std::fs::write(&src, include_str!("../../../examples/clients/null_detector.c"))?;
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let built = std::process::Command::new(&cc).arg("-O2").arg("-o").arg(&exe).arg(&src).status();
    if !built.is_ok_and(|s| s.success()) {
        writeln!(out, "external detector protocol: skipped ({cc} could not compile the C client)")?;
        return Ok(());
    }
    let spec = parallax_external::ClientSpec {
        command: vec![exe.display().to_string()],
        timeout_s: 10.0,
        measured_latency: false,
    };
    let info = parallax_sim::client_info(scene, &Rig::from_scene(scene));
    let mut client = parallax_external::ExternalDetector::start(&spec, &info).map_err(anyhow::Error::msg)?;
    let round_trip = time(frames * 5, || {
        std::hint::black_box(client.perceive(frame, 0.0).expect("the null client answers"));
    });
    drop(client);
    let _ = std::fs::remove_dir_all(&dir);
    let k = frame.intrinsics;
    writeln!(
        out,
        "external detector protocol, {}x{} grey pair out, answer back (C client) {:8.3} ms   (target <= 1 ms)",
        k.width,
        k.height,
        round_trip * 1e3
    )?;
    Ok(())
}

/// What a `parallax.Sim.step()` from Python costs beyond the Rust loop (`python/benches/step.py`
/// on `scenes/box_ahead_2ms.toml`), with the Python `PARALLAX_PYTHON` names (else `python3`)
/// when it has the package (`pip install ./python`).
fn python_step(out: &mut dyn Write) -> anyhow::Result<()> {
    let python = std::env::var("PARALLAX_PYTHON").unwrap_or_else(|_| "python3".into());
    let has = std::process::Command::new(&python).args(["-c", "import parallax._parallax"]).output();
    if !has.is_ok_and(|o| o.status.success()) {
        writeln!(out, "Python step overhead: skipped ({python} has no parallax package: pip install ./python)")?;
        return Ok(());
    }
    let script = std::env::temp_dir().join(format!("parallax-bench-step-{}.py", std::process::id()));
    let ran = std::fs::write(&script, include_str!("../../../python/benches/step.py")).and_then(|_| {
        std::process::Command::new(&python).arg(&script).arg(repo("scenes/box_ahead_2ms.toml")).arg("9").output()
    });
    let _ = std::fs::remove_file(&script);
    match ran {
        Ok(o) if o.status.success() => write!(out, "{}", String::from_utf8_lossy(&o.stdout))?,
        Ok(o) => writeln!(out, "Python step overhead: failed: {}", String::from_utf8_lossy(&o.stderr).trim())?,
        Err(e) => writeln!(out, "Python step overhead: failed: {e}")?,
    }
    Ok(())
}

/// A short sweep of `plans/throughput.toml` (its family and cells, 2 seeds a cell = 12 runs):
/// runs per hour as `parallax eval` runs them.
fn throughput(backend: Backend, out: &mut dyn Write) -> anyhow::Result<()> {
    use parallax_eval::sweep::{Plan, Shard, run_plan};
    let mut plan = Plan::from_file(&repo("plans/throughput.toml")).map_err(anyhow::Error::msg)?;
    plan.seeds = 2;
    let dir = std::env::temp_dir().join(format!("parallax-bench-plan-{}", std::process::id()));
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let stats = run_plan(&plan, &dir, Shard::ALL, cores, 1, backend, None, |_, _| {}).map_err(anyhow::Error::msg)?;
    let _ = std::fs::remove_dir_all(&dir);
    writeln!(
        out,
        "plan throughput (plans/throughput.toml, {} six-second runs on {cores} jobs) {:6.0} runs/hour   (target >= 3000; memory: run the whole plan)",
        stats.runs,
        stats.runs as f64 / stats.wall_s * 3600.0
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_twenty_object_scene_has_twenty_obstacles_at_four_ranges_and_nothing_moves() {
        let scene = Scene::from_str_named(&twenty_objects(), Path::new("<bench>")).unwrap();
        assert_eq!(scene.obstacles.len(), 20);
        let mut ranges: Vec<f64> = scene.obstacles.iter().map(|o| o.at[0]).collect();
        ranges.dedup();
        assert_eq!(ranges, [3.0, 4.5, 6.0, 7.5]);
        assert_eq!(scene.robot.speed, 0.0);
    }

    #[test]
    fn the_files_it_times_are_found_from_anywhere() {
        for f in ["scenes/box_ahead_10ms.toml", "scenes/box_ahead_2ms.toml", "plans/throughput.toml"] {
            assert!(repo(f).is_file(), "{f}");
        }
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
    }
}
