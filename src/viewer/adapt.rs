//! Adaptive resolution: while the camera moves, the viewer casts at the resolution scale that
//! holds a target frame interval; when it stops, it casts once at full scale and then not at all.
//!
//! [`ScaleController`] is pure: it is fed each moving cast's scale, cast time and frame interval
//! and answers the scale for the next one, so the tests can drive it with made-up times.
//!
//! The model: a cast's time is proportional to its pixel count, so to the square of the scale;
//! the rest of a frame (egui's own painting and presenting, the side panel) does not depend on
//! it. With a cast of `c` ms at scale `s` in a frame of `f` ms, the budget for the cast is
//! `target − (f − c)` (at least a quarter of the target), and the scale that fits it is `s · sqrt(budget / c)`. That answer is
//! smoothed in log space (quickly down, so that a slow scene stops stuttering within a few
//! frames; slowly up, so that one fast frame does not bring a slow one back), clamped, and
//! rounded to steps of [`SCALE_STEP`] so that the cast target is not reallocated every frame for
//! a change nobody can see. Still casts are observed too (their interval unknown, the last
//! measured overhead standing in), so a movement's first frame already fits the target.

/// Default target frame interval while moving, in milliseconds (30 fps).
pub const DEFAULT_TARGET_MS: f64 = 33.0;

/// The smallest scale the controller goes to: below a tenth the picture says little.
pub const MIN_SCALE: f32 = 0.1;

/// The scale's granularity.
pub const SCALE_STEP: f32 = 0.025;

/// How far (in log space) one frame moves towards a lower scale the model asks for.
const DOWN_RATE: f64 = 0.7;

/// How far one frame moves towards a higher scale.
const UP_RATE: f64 = 0.25;

/// The least share of the target the controller budgets for a cast. When the rest of the frame
/// alone takes (nearly) the whole target, no scale holds it; the cast then gets this share
/// rather than a budget near zero, which would throw the picture away for a frame rate that
/// cannot be had anyway.
const MIN_BUDGET_SHARE: f64 = 0.25;

/// Picks the resolution scale of moving frames from measured cast times.
#[derive(Clone, Debug, PartialEq)]
pub struct ScaleController {
    target_ms: f64,
    max: f32,
    /// The unrounded scale, in (MIN_SCALE, max].
    level: f64,
    /// The last measured time a frame spends outside its cast, for casts whose frame interval
    /// is unknown (the first of a movement, and still ones).
    overhead_ms: f64,
}

impl ScaleController {
    /// A controller aiming at `target_ms` per frame, never above `max` (the user's scale, 1 by
    /// default). It starts at `max`: the first moving frame shows what the still one would.
    pub fn new(target_ms: f64, max: f32) -> ScaleController {
        let max = clamp_scale(max);
        ScaleController {
            target_ms: sanitize_target(target_ms),
            max,
            level: f64::from(max),
            overhead_ms: 0.0,
        }
    }

    /// Aim at another frame interval (0 or less turns adaptation off: every frame at `max`).
    pub fn set_target_ms(&mut self, target_ms: f64) {
        self.target_ms = sanitize_target(target_ms);
        if !self.adapts() {
            self.level = f64::from(self.max);
        }
    }

    /// Whether moving frames adapt at all.
    pub fn adapts(&self) -> bool {
        self.target_ms > 0.0
    }

    /// The highest scale, also that of still frames.
    pub fn max(&self) -> f32 {
        self.max
    }

    /// Change the highest scale (the panel's slider).
    pub fn set_max(&mut self, max: f32) {
        self.max = clamp_scale(max);
        self.level = self.level.min(f64::from(self.max));
        if !self.adapts() {
            self.level = f64::from(self.max);
        }
    }

    /// The scale for the next moving frame, rounded to [`SCALE_STEP`].
    pub fn scale(&self) -> f32 {
        // In f64, so that whole steps land on the nearest f32 (4 steps are exactly MIN_SCALE).
        let step = f64::from(SCALE_STEP);
        let stepped = ((self.level / step).round() * step) as f32;
        stepped.clamp(MIN_SCALE.min(self.max), self.max)
    }

    /// Learn from a cast: it took `cast_ms` at `scale`, and its frame, from the start of the
    /// previous cast to the start of this one, `interval_ms` (unknown for the first frame of a
    /// movement, a still frame, or one after a pause: the last known overhead stands in). Still
    /// casts count too, so that the first frame of a movement already gets a scale that fits.
    /// Returns the next scale.
    pub fn observe(&mut self, scale: f32, cast_ms: f64, interval_ms: Option<f64>) -> f32 {
        let usable = self.adapts() && cast_ms.is_finite() && cast_ms > 0.0 && scale > 0.0;
        if !usable {
            return self.scale();
        }
        // What the frame spends outside the cast; an interval shorter than its cast (a clock
        // artefact) means none.
        let overhead = match interval_ms.filter(|f| f.is_finite()) {
            Some(f) => {
                self.overhead_ms = (f - cast_ms).max(0.0);
                self.overhead_ms
            }
            None => self.overhead_ms,
        };
        let budget = (self.target_ms - overhead).max(MIN_BUDGET_SHARE * self.target_ms);
        let ideal = f64::from(scale) * (budget / cast_ms).sqrt();
        let lo = f64::from(MIN_SCALE.min(self.max));
        let ideal = ideal.clamp(lo, f64::from(self.max));
        let rate = if ideal < self.level {
            DOWN_RATE
        } else {
            UP_RATE
        };
        let level = (self.level.ln() + rate * (ideal.ln() - self.level.ln())).exp();
        self.level = level.clamp(lo, f64::from(self.max));
        self.scale()
    }
}

fn clamp_scale(s: f32) -> f32 {
    if s.is_finite() {
        s.clamp(MIN_SCALE, 1.0)
    } else {
        1.0
    }
}

fn sanitize_target(ms: f64) -> f64 {
    if ms.is_finite() { ms.max(0.0) } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scene whose full-scale cast takes `full_ms` and whose frames spend `overhead_ms`
    /// besides: run `frames` moving frames and return the scales chosen.
    fn fly(c: &mut ScaleController, full_ms: f64, overhead_ms: f64, frames: usize) -> Vec<f32> {
        let mut scales = Vec::new();
        for _ in 0..frames {
            let s = c.scale();
            let cast = full_ms * f64::from(s) * f64::from(s);
            c.observe(s, cast, Some(cast + overhead_ms));
            scales.push(c.scale());
        }
        scales
    }

    #[test]
    fn a_slow_scene_goes_down_to_the_target_and_a_fast_one_back_up() {
        let mut c = ScaleController::new(33.0, 1.0);
        assert_eq!(c.scale(), 1.0, "starts at full scale");
        // The bunny on lavapipe: ~200 ms at full scale, ~8 ms of egui besides.
        let down = fly(&mut c, 200.0, 8.0, 30);
        assert!(down[0] < 1.0, "goes down at once: {down:?}");
        let s = *down.last().unwrap();
        // The cast should take the frame's budget, 25 ms: sqrt(25/200) = 0.354.
        assert!((s - 0.354).abs() <= 0.03, "settles near 0.35: {down:?}");
        let frame = 200.0 * f64::from(s * s) + 8.0;
        assert!((frame - 33.0).abs() < 5.0, "holds the target: {frame} ms");
        assert!(
            down.windows(2).all(|w| w[1] <= w[0] + 1e-6),
            "monotone, no oscillation: {down:?}"
        );

        // Now a cheap view (looking at the sky): back up to full scale, more slowly.
        let up = fly(&mut c, 4.0, 8.0, 40);
        assert!(up[0] > s && up[0] < 1.0, "up, but not in one jump: {up:?}");
        assert_eq!(*up.last().unwrap(), 1.0, "back to full scale: {up:?}");
    }

    #[test]
    fn clamps_and_steps() {
        let mut c = ScaleController::new(33.0, 1.0);
        // Hopelessly slow: the floor, not zero.
        fly(&mut c, 1e6, 0.0, 50);
        assert_eq!(c.scale(), MIN_SCALE);
        // An overhead above the target alone: the cast gets a quarter of the target,
        // sqrt(8.25 / 50) = 0.41.
        let mut c = ScaleController::new(33.0, 1.0);
        fly(&mut c, 50.0, 60.0, 50);
        assert!((c.scale() - 0.4).abs() < 0.03, "{}", c.scale());
        // The user's scale caps it.
        let mut c = ScaleController::new(33.0, 0.5);
        fly(&mut c, 1.0, 0.0, 50);
        assert_eq!(c.scale(), 0.5);
        // Steps of SCALE_STEP.
        let mut c = ScaleController::new(33.0, 1.0);
        for s in fly(&mut c, 300.0, 3.0, 20) {
            let k = s / SCALE_STEP;
            assert!((k - k.round()).abs() < 1e-3, "{s} is not a step");
        }
    }

    #[test]
    fn off_and_bad_input() {
        let mut c = ScaleController::new(0.0, 0.8);
        assert!(!c.adapts());
        assert_eq!(
            c.observe(0.8, 500.0, Some(510.0)),
            0.8,
            "off: the user's scale"
        );
        let mut c = ScaleController::new(33.0, 1.0);
        assert_eq!(c.observe(1.0, f64::NAN, None), 1.0);
        assert_eq!(c.observe(1.0, 0.0, None), 1.0);
        assert!(
            c.observe(1.0, 100.0, None) < 1.0,
            "no interval: the cast alone"
        );
        // A still cast at full scale seeds the first moving frame's scale.
        let mut fresh = ScaleController::new(33.0, 1.0);
        fresh.observe(1.0, 200.0, None);
        assert!(fresh.scale() < 0.6, "{}", fresh.scale());
        // And the overhead measured before counts when the interval is unknown.
        let mut seen = ScaleController::new(33.0, 1.0);
        seen.observe(1.0, 200.0, Some(230.0));
        let mut unseen = ScaleController::new(33.0, 1.0);
        unseen.observe(1.0, 200.0, Some(200.0));
        assert!(
            seen.observe(0.5, 50.0, None) < unseen.observe(0.5, 50.0, None),
            "30 ms of overhead leave less for the cast"
        );
        c.set_target_ms(0.0);
        assert_eq!(
            c.scale(),
            1.0,
            "turning it off goes back to the user's scale"
        );
    }
}
