//! Differential fuzzing of the GPU kernel against the f64 reference (`pinhole fuzz-diff`,
//! [`pinhole::fuzzdiff`]): a short always-on run, and each finding of the long runs as a literal
//! scene and ray with the answer it must give.

mod common;

use common::gpu;
use glam::{DAffine3, DMat3, DVec3};
use pinhole::fuzzdiff::{self, Batcher, Case, DriveOptions, Mode, Probe, Verdict};
use pinhole::scene::Geometry;

fn case(shapes: Vec<Geometry>, probes: Vec<Probe>) -> Case {
    Case {
        seed: 0,
        index: 0,
        mode: Mode::Normal,
        scene: fuzzdiff::scene_of(shapes),
        probes,
    }
}

fn closest(origin: DVec3, dir: DVec3) -> Probe {
    Probe {
        origin,
        dir,
        t_max: f64::INFINITY,
        any_hit: false,
    }
}

/// The GPU's (t, primitive) per ray of `c`, through the fuzzer's own batched generic kernel.
fn gpu_hits(c: &Case) -> Vec<Option<(f64, u32)>> {
    let g = gpu();
    let (p, rays) = fuzzdiff::prepare(c);
    let spec = fuzzdiff::probe_spec(&p, pinhole::Methods::default());
    let (aov, ids) = Batcher::new()
        .cast(&g.device, &g.queue, &spec, &[(&p, &rays)])
        .unwrap_or_else(|e| panic!("{e}"))
        .pop()
        .unwrap();
    ids.iter()
        .zip(&aov)
        .map(|(&i, a)| (i != u32::MAX).then_some((a.t as f64, i)))
        .collect()
}

fn verdicts(c: &Case) -> Vec<Verdict> {
    let g = gpu();
    fuzzdiff::run_one(&g.device, &g.queue, &mut Batcher::new(), c).unwrap_or_else(|e| panic!("{e}"))
}

/// A few hundred executions of seed 1 agree with the reference within the tolerance
/// (`fuzzdiff::Tolerance`); the long runs (README, "Differential fuzzing") run millions.
#[test]
fn short_run_agrees_with_the_reference() {
    let g = gpu();
    let opts = DriveOptions {
        seed: 1,
        execs: 400,
        batch: 200,
        ..Default::default()
    };
    let t = fuzzdiff::drive(
        &g.device,
        &g.queue,
        &mut Batcher::new(),
        &opts,
        |_, _, _| {},
    )
    .unwrap_or_else(|e| panic!("{e}"));
    g.errors
        .check("fuzz-diff")
        .unwrap_or_else(|e| panic!("{e}"));
    eprintln!("{t:?}");
    assert_eq!(t.execs, 400);
    assert_eq!(t.rays, 400 * 8);
    assert!(t.failures.is_empty(), "{:?}", t.failures);
    // Most rays agree outright; the explanations are the exception.
    assert!(t.agree as f64 >= 0.99 * t.rays as f64, "{t:?}");
}

/// Generation is deterministic per (seed, index), whatever else ran before.
#[test]
fn executions_are_reproducible_from_seed_and_index() {
    let a = fuzzdiff::generate(7, 12345, Mode::Normal, 8);
    let b = fuzzdiff::generate(7, 12345, Mode::Normal, 8);
    assert_eq!(a.scene.shapes, b.scene.shapes);
    assert_eq!(a.probes, b.probes);
    let c = fuzzdiff::generate(7, 12346, Mode::Normal, 8);
    assert_ne!(a.probes, c.probes);
    // Every kind turns up.
    let mut kinds = std::collections::BTreeSet::new();
    for i in 0..2000 {
        for s in fuzzdiff::generate(1, i, Mode::Normal, 1).scene.shapes {
            kinds.insert(s.geometry.kind());
        }
    }
    assert_eq!(kinds.len(), pinhole::scene::Kind::ALL.len(), "{kinds:?}");
}

/// The judge fails what it should: a GPU answer moved far off is no agreement.
#[test]
fn judge_rejects_a_wrong_answer() {
    let c = case(
        vec![Geometry::Sphere {
            center: DVec3::ZERO,
            radius: 1.0,
        }],
        vec![closest(DVec3::new(-5.0, 0.0, 0.0), DVec3::X)],
    );
    let (p, _) = fuzzdiff::prepare(&c);
    let r = pinhole::reference::Reference::new(&c.scene, &p.accel);
    let judge = |a| fuzzdiff::judge(&c, &r, p.origin(), 0, a);
    use fuzzdiff::GpuAnswer::Closest;
    assert_eq!(judge(Closest(Some((4.0, 0)))), Verdict::Agree);
    assert!(matches!(judge(Closest(Some((4.01, 0)))), Verdict::Fail(_)));
    assert!(matches!(judge(Closest(None)), Verdict::Fail(_)));
    assert!(matches!(judge(Closest(Some((4.0, 1)))), Verdict::Fail(_)));
}
