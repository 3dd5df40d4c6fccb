//! Fly-camera math for the viewer. Nothing here needs a window or a GPU, so it is unit-tested
//! on its own.

use crate::geom::Aabb;
use crate::scene::{Camera, FovSpan};
use glam::{DQuat, DVec3};

/// Fraction of the scene's diagonal flown per second at speed factor 1: the whole scene is
/// crossed in about four seconds, whatever its units.
pub const SPEED_PER_SCENE_SIZE: f64 = 0.25;

/// How much faster Shift flies.
pub const FAST_FACTOR: f64 = 4.0;

/// Speed factor change per scroll-wheel notch.
pub const SCROLL_STEP: f64 = 1.2;

/// In orbit mode, the factor one scroll notch multiplies the distance to the pivot by.
pub const DOLLY_STEP: f64 = 1.0 / 1.2;

/// Range of the speed factor, so that scrolling cannot make the camera stop or vanish.
pub const SPEED_FACTOR_RANGE: (f64, f64) = (1e-3, 1e3);

/// Largest angle between the view direction and the horizon. Looking straight up or down would
/// make "up" undefined and the yaw axis spin the picture.
pub const MAX_ELEVATION: f64 = 89.0 * std::f64::consts::PI / 180.0;

/// What the user asks of the camera this frame, already mapped from keys.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FlyInput {
    /// W (+1) / S (−1): along the view direction.
    pub forward: f64,
    /// D (+1) / A (−1): sideways.
    pub right: f64,
    /// E (+1) / Q (−1): along the world up.
    pub up: f64,
    /// Shift: [`FAST_FACTOR`] times faster.
    pub fast: bool,
}

impl FlyInput {
    /// Whether any movement key is held.
    pub fn is_moving(&self) -> bool {
        self.forward != 0.0 || self.right != 0.0 || self.up != 0.0
    }
}

/// A camera that flies through a scene: translation in the camera's own frame, yaw about a fixed
/// world up, pitch clamped short of that up.
#[derive(Clone, Debug)]
pub struct FlyCamera {
    home: Camera,
    camera: Camera,
    world_up: DVec3,
    scene_size: f64,
    speed_factor: f64,
}

/// The world axis closest to `camera.up`, which is what the scene file most likely gave as "up"
/// before it was made perpendicular to the view direction. Falls back to the camera's own up.
pub fn world_up_for(camera: &Camera) -> DVec3 {
    let u = camera.up;
    let a = u.abs();
    let axis = if a.x >= a.y && a.x >= a.z {
        DVec3::X * u.x.signum()
    } else if a.y >= a.z {
        DVec3::Y * u.y.signum()
    } else {
        DVec3::Z * u.z.signum()
    };
    // The nearest axis is within 54.7° of `up`, so within 54.7° of the horizon of `towards`: the
    // pitch clamp never bites at home. A NaN-free guard all the same.
    if axis.dot(camera.towards).abs() < MAX_ELEVATION.sin() {
        axis
    } else {
        u
    }
}

/// The size that movement speed scales with: the diagonal of the scene's bounds.
pub fn scene_size(bounds: &Aabb) -> f64 {
    let d = bounds.diagonal().length();
    if d.is_finite() && d > 0.0 { d } else { 1.0 }
}

impl FlyCamera {
    /// A camera that starts at (and returns with Home to) `home`, in a scene with `bounds`.
    pub fn new(home: Camera, bounds: &Aabb) -> FlyCamera {
        FlyCamera {
            home,
            camera: home,
            world_up: world_up_for(&home),
            scene_size: scene_size(bounds),
            speed_factor: 1.0,
        }
    }

    /// The current camera.
    pub fn camera(&self) -> Camera {
        self.camera
    }

    /// The camera Home returns to.
    pub fn home_camera(&self) -> Camera {
        self.home
    }

    /// The axis yaw turns about and Q/E move along.
    pub fn world_up(&self) -> DVec3 {
        self.world_up
    }

    /// Back to the home camera and the default speed.
    pub fn home(&mut self) {
        self.camera = self.home;
        self.speed_factor = 1.0;
    }

    /// Replace the current camera (a scripted path); the world up stays.
    pub fn set_camera(&mut self, camera: Camera) {
        self.camera = camera;
    }

    /// The multiplier the scroll wheel sets.
    pub fn speed_factor(&self) -> f64 {
        self.speed_factor
    }

    /// Scene units per second without Shift.
    pub fn speed(&self) -> f64 {
        self.scene_size * SPEED_PER_SCENE_SIZE * self.speed_factor
    }

    /// Change the speed by `notches` scroll-wheel steps (positive: faster).
    pub fn scroll(&mut self, notches: f64) {
        if notches.is_finite() {
            let (lo, hi) = SPEED_FACTOR_RANGE;
            self.speed_factor = (self.speed_factor * SCROLL_STEP.powf(notches)).clamp(lo, hi);
        }
    }

    /// Move for `dt` seconds. Diagonal movement is no faster than straight. Returns whether the
    /// camera moved.
    pub fn fly(&mut self, input: FlyInput, dt: f64) -> bool {
        let c = &self.camera;
        let dir = c.towards * input.forward + c.right() * input.right + self.world_up * input.up;
        let Some(dir) = dir.try_normalize() else {
            return false;
        };
        if !(dt.is_finite() && dt > 0.0) {
            return false;
        }
        let speed = self.speed() * if input.fast { FAST_FACTOR } else { 1.0 };
        self.camera.eye += dir * speed * dt;
        true
    }

    /// Turn by `yaw` radians to the right and `pitch` radians up. Pitch stops at
    /// [`MAX_ELEVATION`]; the camera's roll about its view direction is kept, so a level camera
    /// stays level.
    pub fn look(&mut self, yaw: f64, pitch: f64) -> bool {
        if !(yaw.is_finite() && pitch.is_finite()) || (yaw == 0.0 && pitch == 0.0) {
            return false;
        }
        let (mut t, mut u) = (self.camera.towards, self.camera.up);
        // Turning right is a negative rotation about up in a right-handed frame.
        let q = DQuat::from_axis_angle(self.world_up, -yaw);
        t = q * t;
        u = q * u;
        let elevation = t.dot(self.world_up).clamp(-1.0, 1.0).asin();
        let wanted = (elevation + pitch).clamp(-MAX_ELEVATION, MAX_ELEVATION);
        let right = t.cross(u).normalize();
        let q = DQuat::from_axis_angle(right, wanted - elevation);
        t = (q * t).normalize();
        // Gram-Schmidt against drift: `up` stays a unit vector perpendicular to `towards`.
        u = (q * u).reject_from_normalized(t).normalize();
        if !(t.is_finite() && u.is_finite()) {
            return false;
        }
        self.camera.towards = t;
        self.camera.up = u;
        true
    }

    /// Orbit about `pivot`: turn by `yaw` radians about the world up and `pitch` radians about
    /// the camera's right, both through `pivot`. Eye and view turn together, so the pivot stays
    /// where it is on screen (and at the same distance); pitch stops at [`MAX_ELEVATION`] as in
    /// [`look`](Self::look).
    pub fn orbit(&mut self, pivot: DVec3, yaw: f64, pitch: f64) -> bool {
        let before = self.camera;
        if !self.look(yaw, pitch) {
            return false;
        }
        // The rotation that took the old frame to the new one, applied to the eye's offset.
        let from = DQuat::from_mat3(&glam::DMat3::from_cols(
            before.towards,
            before.up,
            before.right(),
        ));
        let to = DQuat::from_mat3(&glam::DMat3::from_cols(
            self.camera.towards,
            self.camera.up,
            self.camera.right(),
        ));
        let q = to * from.inverse();
        let eye = pivot + q * (before.eye - pivot);
        if !eye.is_finite() {
            self.camera = before;
            return false;
        }
        self.camera.eye = eye;
        true
    }

    /// Slide the camera sideways by `right` and along its up by `up`, in scene units.
    pub fn pan(&mut self, right: f64, up: f64) {
        let d = self.camera.right() * right + self.camera.up * up;
        if d.is_finite() {
            self.camera.eye += d;
        }
    }

    /// Move towards `pivot` by [`DOLLY_STEP`] of the distance per notch (away for negative
    /// notches), never reaching it.
    pub fn dolly(&mut self, pivot: DVec3, notches: f64) {
        let offset = self.camera.eye - pivot;
        let f = DOLLY_STEP.powf(notches);
        let eye = pivot + offset * f;
        // Not closer than a millionth of the scene, so that the pivot is never reached.
        if eye.is_finite() && (eye - pivot).length() > self.scene_size * 1e-6 {
            self.camera.eye = eye;
        }
    }

    /// Set the full vertical field of view (edges of the image), in radians.
    pub fn set_fov(&mut self, fov_y: f64) {
        if fov_y.is_finite() && fov_y > 0.0 && fov_y < std::f64::consts::PI * 0.99 {
            self.camera.fov_y = fov_y;
            self.camera.span = FovSpan::Edges;
        }
    }
}

/// Longest gap between two moving frames that still counts as flying time. A longer one is a
/// pause (the window was dragged, the machine slept, a scene was uploaded): the camera then moves
/// by one [`NOMINAL_FRAME_S`] instead of jumping. A merely slow frame, even a 500 ms one, is
/// flown in full, so that the speed shown is the speed flown at any frame rate.
pub const PAUSE_S: f64 = 1.0;

/// The step of the first moving frame after a pause or an idle spell: one 60 Hz frame.
pub const NOMINAL_FRAME_S: f64 = 1.0 / 60.0;

/// Turns frame timestamps into the time step a moving camera flies.
///
/// Pure, so that the tests can drive it with a simulated clock: timestamps are seconds from
/// any fixed epoch.
#[derive(Clone, Copy, Debug, Default)]
pub struct FlightClock {
    last: Option<f64>,
}

impl FlightClock {
    /// The step for a frame at `now` in which the camera is asked to move; `moving == false`
    /// (nothing held) returns 0 and forgets the last frame, so that the next key press starts
    /// with a nominal step rather than with the idle time.
    pub fn step(&mut self, now: f64, moving: bool) -> f64 {
        if !moving {
            self.last = None;
            return 0.0;
        }
        let dt = match self.last.replace(now) {
            Some(t) if now - t > 0.0 && now - t <= PAUSE_S => now - t,
            // The first frame of a press, a pause, or a clock that went backwards.
            _ => NOMINAL_FRAME_S,
        };
        if dt.is_finite() { dt } else { NOMINAL_FRAME_S }
    }
}

/// Speed notches in a frame's mouse-wheel events: one per wheel line, and the same for pixel
/// (touchpad) deltas counted in lines of `points_per_line` points, egui's own conversion
/// ([`egui::InputOptions::line_scroll_speed`]); a page is [`LINES_PER_PAGE`] lines. Read from
/// the raw events rather than egui's smoothed scroll, which spreads one notch over several
/// frames and scales it by the line speed.
pub fn wheel_notches(events: &[egui::Event], points_per_line: f32) -> f64 {
    let per_line = f64::from(points_per_line.max(1.0));
    events
        .iter()
        .map(|e| match e {
            egui::Event::MouseWheel { unit, delta, .. } => {
                let y = f64::from(delta.y);
                match unit {
                    egui::MouseWheelUnit::Line => y,
                    egui::MouseWheelUnit::Point => y / per_line,
                    egui::MouseWheelUnit::Page => y * LINES_PER_PAGE,
                }
            }
            _ => 0.0,
        })
        .sum()
}

/// Lines a wheel "page" counts as (a rare unit; winit never sends it on X11 or Wayland).
pub const LINES_PER_PAGE: f64 = 10.0;

/// Split a command line into words as a POSIX shell would for the quoting [`shell_quote`]
/// produces (and double quotes and backslashes besides); `None` for an unterminated quote.
pub fn shell_words(text: &str) -> Option<Vec<String>> {
    let mut words = Vec::new();
    let mut word = String::new();
    let mut in_word = false;
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        match c {
            '\'' => {
                in_word = true;
                loop {
                    match chars.next()? {
                        '\'' => break,
                        c => word.push(c),
                    }
                }
            }
            '"' => {
                in_word = true;
                loop {
                    match chars.next()? {
                        '"' => break,
                        '\\' => word.push(chars.next()?),
                        c => word.push(c),
                    }
                }
            }
            '\\' => {
                in_word = true;
                // A backslash-newline continues the line.
                match chars.next() {
                    Some('\n') | None => {}
                    Some(c) => word.push(c),
                }
            }
            c if c.is_whitespace() => {
                if in_word {
                    words.push(std::mem::take(&mut word));
                    in_word = false;
                }
            }
            c => {
                in_word = true;
                word.push(c);
            }
        }
    }
    if in_word {
        words.push(word);
    }
    Some(words)
}

/// The camera of a `pinhole render …` command (what Copy camera puts on the clipboard, or one
/// typed by hand): `--eye` and `--look-at` are needed, `--up` defaults to `up` and `--fov`
/// (the full vertical angle between the image's edges, in degrees) to `fov_y` (radians). Other
/// arguments are ignored.
pub fn camera_from_command(text: &str, up: DVec3, fov_y: f64) -> Result<Camera, String> {
    let words = shell_words(text).ok_or("unterminated quote")?;
    let value = |flag: &str| -> Option<String> {
        let eq = format!("{flag}=");
        words.iter().enumerate().rev().find_map(|(i, w)| {
            if w == flag {
                words.get(i + 1).cloned()
            } else {
                w.strip_prefix(&eq).map(str::to_string)
            }
        })
    };
    let vector = |flag: &str, v: Option<String>| -> Result<Option<DVec3>, String> {
        v.map(|v| crate::scene::parse_xyz(&v).map_err(|e| format!("{flag} {v}: {e}")))
            .transpose()
    };
    let eye = vector("--eye", value("--eye"))?.ok_or("no --eye in the command")?;
    let at = vector("--look-at", value("--look-at"))?.ok_or("no --look-at in the command")?;
    let up = vector("--up", value("--up"))?.unwrap_or(up);
    let fov_y = match value("--fov") {
        Some(f) => f
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|f| f.is_finite() && *f > 0.0 && *f < 180.0)
            .ok_or_else(|| format!("--fov {f}: not an angle in degrees"))?
            .to_radians(),
        None => fov_y,
    };
    Camera::look_at(eye, at, up, fov_y)
}

/// Quote `s` for a POSIX shell if it needs it.
pub fn shell_quote(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-+,:=@%".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

fn v3(v: DVec3) -> String {
    // `{}` on f64 prints the shortest text that parses back to the same number.
    format!("{},{},{}", v.x, v.y, v.z)
}

/// The `pinhole render` arguments (after the scene) that reproduce `camera` at `width` × `height`:
/// `--size`, `--eye`, `--look-at`, `--up` and `--fov` (full vertical angle between the image's
/// edges, as `render` takes it).
pub fn render_args(camera: &Camera, width: u32, height: u32) -> Vec<String> {
    // A look-at point far enough out that `look_at - eye` keeps the direction's precision even
    // for an eye far from the origin.
    let reach = 1.0 + camera.eye.length();
    let look_at = camera.eye + camera.towards * reach;
    vec![
        "--size".into(),
        format!("{width}x{height}"),
        "--eye".into(),
        v3(camera.eye),
        "--look-at".into(),
        v3(look_at),
        "--up".into(),
        v3(camera.up),
        "--fov".into(),
        format!("{}", camera.edge_fov_y(height).to_degrees()),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn level_camera() -> Camera {
        Camera::look_at(
            DVec3::new(0.0, 1.0, 5.0),
            DVec3::new(0.0, 1.0, 0.0),
            DVec3::Y,
            40f64.to_radians(),
        )
        .unwrap()
    }

    fn bounds(size: f64) -> Aabb {
        Aabb::new(DVec3::ZERO, DVec3::splat(size / 3f64.sqrt()))
    }

    #[test]
    fn speed_scales_with_scene_size() {
        let forward = FlyInput {
            forward: 1.0,
            ..Default::default()
        };
        for size in [1e-3, 1.0, 250.0, 1e5] {
            let mut f = FlyCamera::new(level_camera(), &bounds(size));
            assert!(f.fly(forward, 1.0));
            let moved = (f.camera().eye - level_camera().eye).length();
            assert!(
                (moved / size - SPEED_PER_SCENE_SIZE).abs() < 1e-9,
                "size {size}: moved {moved}"
            );
        }
    }

    #[test]
    fn shift_scroll_and_diagonals() {
        let b = bounds(10.0);
        let mut f = FlyCamera::new(level_camera(), &b);
        let base = f.speed();
        f.scroll(2.0);
        assert!((f.speed() / base - SCROLL_STEP * SCROLL_STEP).abs() < 1e-12);
        f.scroll(1e9);
        assert_eq!(f.speed_factor(), SPEED_FACTOR_RANGE.1);
        f.scroll(f64::NAN);
        assert_eq!(f.speed_factor(), SPEED_FACTOR_RANGE.1);

        let mut g = FlyCamera::new(level_camera(), &b);
        let start = g.camera().eye;
        g.fly(
            FlyInput {
                forward: 1.0,
                right: 1.0,
                up: 1.0,
                fast: true,
            },
            0.5,
        );
        let moved = (g.camera().eye - start).length();
        assert!((moved - base * FAST_FACTOR * 0.5).abs() < 1e-9, "{moved}");
        assert!(!g.fly(FlyInput::default(), 1.0), "no keys, no movement");
    }

    #[test]
    fn movement_follows_the_camera_frame() {
        let mut f = FlyCamera::new(level_camera(), &bounds(4.0));
        let c = f.camera();
        f.fly(
            FlyInput {
                right: 1.0,
                ..Default::default()
            },
            1.0,
        );
        let d = (f.camera().eye - c.eye).normalize();
        assert!((d - c.right()).length() < 1e-12);
        f.home();
        f.fly(
            FlyInput {
                up: -1.0,
                ..Default::default()
            },
            1.0,
        );
        let d = (f.camera().eye - c.eye).normalize();
        assert!((d + DVec3::Y).length() < 1e-12, "Q moves along world down");
    }

    #[test]
    fn look_around_keeps_up_sane() {
        let mut f = FlyCamera::new(level_camera(), &bounds(1.0));
        // A long, jerky drag: many small and some huge turns, up and down past the poles.
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for i in 0..5000 {
            let big = if i % 97 == 0 { 10.0 } else { 0.05 };
            f.look(next() * big, next() * big);
            let c = f.camera();
            let up = f.world_up();
            assert!((c.towards.length() - 1.0).abs() < 1e-12);
            assert!((c.up.length() - 1.0).abs() < 1e-12);
            assert!(c.towards.dot(c.up).abs() < 1e-12, "up ⟂ towards");
            let elevation = c.towards.dot(up).asin();
            assert!(elevation.abs() <= MAX_ELEVATION + 1e-9, "{elevation}");
            assert!(c.up.dot(up) > 0.0, "the picture never turns upside down");
            assert!(c.right().dot(up).abs() < 1e-9, "a level camera stays level");
            // The camera stays usable for rendering.
            Camera::new(c.eye, c.towards, c.up, c.fov_y, c.span).unwrap();
        }
    }

    #[test]
    fn look_turns_the_expected_way() {
        let mut f = FlyCamera::new(level_camera(), &bounds(1.0));
        f.look(0.1, 0.0);
        assert!(f.camera().towards.x > 0.0, "positive yaw turns right");
        f.home();
        f.look(0.0, 0.1);
        assert!(f.camera().towards.y > 0.0, "positive pitch looks up");
        f.home();
        f.look(0.0, 10.0);
        let e = f.camera().towards.dot(DVec3::Y).asin();
        assert!((e - MAX_ELEVATION).abs() < 1e-9, "pitch stops short of up");
    }

    #[test]
    fn home_resets_camera_and_speed() {
        let home = level_camera();
        let mut f = FlyCamera::new(home, &bounds(3.0));
        f.fly(
            FlyInput {
                forward: 1.0,
                ..Default::default()
            },
            2.0,
        );
        f.look(1.0, 0.3);
        f.scroll(5.0);
        f.set_fov(1.0);
        assert_ne!(f.camera(), home);
        f.home();
        assert_eq!(f.camera(), home, "exactly the scene's camera again");
        assert_eq!(f.speed_factor(), 1.0);
    }

    #[test]
    fn world_up_is_the_nearest_axis() {
        let c = Camera::look_at(DVec3::new(0.0, 5.0, 5.0), DVec3::ZERO, DVec3::Y, 1.0).unwrap();
        assert_eq!(world_up_for(&c), DVec3::Y);
        let z_up = Camera::look_at(DVec3::new(5.0, 0.0, 1.0), DVec3::ZERO, DVec3::Z, 1.0).unwrap();
        assert_eq!(world_up_for(&z_up), DVec3::Z);
        let down =
            Camera::look_at(DVec3::new(0.0, 5.0, 0.0), DVec3::ZERO, DVec3::NEG_Z, 1.0).unwrap();
        assert_eq!(world_up_for(&down), DVec3::NEG_Z);
    }

    #[test]
    fn render_args_round_trip() {
        let c = Camera::new(
            DVec3::new(-1.25, 1e-7, 3.0e4),
            DVec3::new(0.3, -0.2, -1.0),
            DVec3::Y,
            37.5f64.to_radians(),
            FovSpan::Edges,
        )
        .unwrap();
        let a = render_args(&c, 320, 240);
        assert_eq!(a[0..2], ["--size", "320x240"]);
        let parse = |s: &str| -> DVec3 {
            let v: Vec<f64> = s.split(',').map(|x| x.parse().unwrap()).collect();
            DVec3::new(v[0], v[1], v[2])
        };
        assert_eq!(parse(&a[3]), c.eye);
        let back = Camera::new(
            parse(&a[3]),
            parse(&a[5]) - parse(&a[3]),
            parse(&a[7]),
            a[9].parse::<f64>().unwrap().to_radians(),
            FovSpan::Edges,
        )
        .unwrap();
        assert!((back.towards - c.towards).length() < 1e-12);
        assert!((back.up - c.up).length() < 1e-12);
        assert!((back.fov_y - c.fov_y).abs() < 1e-12);
    }

    #[test]
    fn quoting() {
        assert_eq!(
            shell_quote("scenes/ray/snowman.ray"),
            "scenes/ray/snowman.ray"
        );
        assert_eq!(shell_quote("my scene's.obj"), r"'my scene'\''s.obj'");
        assert_eq!(shell_quote(""), "''");
    }

    /// Hold W for `seconds` at `fps` frames per second (with a little jitter), from a standing
    /// start; return the distance flown.
    fn hold_forward(seconds: f64, fps: f64) -> f64 {
        let mut fly = FlyCamera::new(level_camera(), &bounds(10.0));
        let start = fly.camera().eye;
        let mut clock = FlightClock::default();
        let input = FlyInput {
            forward: 1.0,
            ..Default::default()
        };
        // The key goes down at t = 0; frames come every 1/fps thereafter.
        let mut t = 0.0;
        let mut i = 0u32;
        while t < seconds {
            let dt = clock.step(t, true);
            fly.fly(input, dt);
            let jitter = if i.is_multiple_of(2) { 0.9 } else { 1.1 };
            t += jitter / fps;
            i += 1;
        }
        clock.step(t, false);
        (fly.camera().eye - start).length()
    }

    #[test]
    fn flight_covers_the_same_distance_at_any_frame_rate() {
        // At speed 1 the scene's diagonal (10) takes 1 / SPEED_PER_SCENE_SIZE = 4 s.
        let seconds = 1.0 / SPEED_PER_SCENE_SIZE;
        for fps in [60.0, 30.0, 7.0, 4.0, 2.0] {
            let d = hold_forward(seconds, fps);
            eprintln!("W held {seconds} s at {fps} fps: flew {d:.3} of the diagonal's 10");
            // The first frame flies one nominal frame, and the last frame lands up to one frame
            // interval past `seconds`: within 1.1 frame intervals of the scene's size.
            let slack = 10.0 * SPEED_PER_SCENE_SIZE * (1.1 / fps + NOMINAL_FRAME_S);
            assert!(
                (d - 10.0).abs() <= slack,
                "{fps} fps flew {d} in {seconds} s, not 10 ± {slack}"
            );
        }
        let (fast, slow) = (hold_forward(2.0, 60.0), hold_forward(2.0, 4.0));
        assert!(
            (fast - slow).abs() < 0.2 * fast,
            "60 fps flew {fast}, 4 fps {slow}"
        );
    }

    #[test]
    fn a_pause_is_not_flown() {
        let mut clock = FlightClock::default();
        assert_eq!(
            clock.step(0.0, true),
            NOMINAL_FRAME_S,
            "first frame of a press"
        );
        assert!(
            (clock.step(0.5, true) - 0.5).abs() < 1e-12,
            "a slow frame counts in full"
        );
        assert_eq!(
            clock.step(5.0, true),
            NOMINAL_FRAME_S,
            "a 4.5 s pause does not"
        );
        assert_eq!(clock.step(5.0, false), 0.0);
        assert_eq!(
            clock.step(9.0, true),
            NOMINAL_FRAME_S,
            "idle time is not flown"
        );
        assert_eq!(
            clock.step(8.0, true),
            NOMINAL_FRAME_S,
            "nor a clock going back"
        );
    }

    fn wheel(unit: egui::MouseWheelUnit, y: f32) -> egui::Event {
        egui::Event::MouseWheel {
            unit,
            delta: egui::vec2(0.0, y),
            phase: egui::TouchPhase::Move,
            modifiers: egui::Modifiers::NONE,
            source: egui::MouseWheelSource::Unknown,
        }
    }

    #[test]
    fn one_notch_is_one_scroll_step_in_lines_and_pixels() {
        use egui::MouseWheelUnit::{Line, Point};
        let notch = |events: &[egui::Event]| {
            let mut fly = FlyCamera::new(level_camera(), &bounds(10.0));
            fly.scroll(wheel_notches(events, 40.0));
            fly.speed_factor()
        };
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert!(close(notch(&[wheel(Line, 1.0)]), 1.2));
        assert!(
            close(notch(&[wheel(Point, 40.0)]), 1.2),
            "40 points = 1 line"
        );
        // A touchpad spreads a notch's worth over several events.
        let spread: Vec<_> = (0..8).map(|_| wheel(Point, 5.0)).collect();
        assert!(close(notch(&spread), 1.2));
        assert!(close(notch(&[wheel(Line, -1.0)]), 1.0 / 1.2));
        assert!(close(notch(&[wheel(Line, 1.0), wheel(Line, 1.0)]), 1.44));
        let other = [egui::Event::PointerGone, wheel(Line, 0.0)];
        assert_eq!(notch(&other), 1.0);
    }

    #[test]
    fn a_copied_command_pastes_back() {
        let c = Camera::look_at(
            DVec3::new(1.5, -2.25, 1e5 + 0.125),
            DVec3::new(0.0, 0.5, 0.0),
            DVec3::Z,
            33f64.to_radians(),
        )
        .unwrap();
        let mut words = vec![
            "pinhole".to_string(),
            "render".into(),
            shell_quote("my scenes/it's.obj"),
        ];
        words.extend(render_args(&c, 640, 480).iter().map(|w| shell_quote(w)));
        words.push("--shade".into());
        words.push("normal".into());
        let text = words.join(" ");
        let p = camera_from_command(&text, DVec3::Y, 1.0).unwrap();
        assert!((p.eye - c.eye).length() < 1e-9, "{text}");
        assert!((p.towards - c.towards).length() < 1e-9, "{text}");
        assert!((p.up - c.up).length() < 1e-9);
        assert!((p.edge_fov_y(480) - c.edge_fov_y(480)).abs() < 1e-12);
        // `--flag=value`, a line continuation, and defaults for up and fov.
        let p = camera_from_command(
            "pinhole render x.ray --eye=0,0,5 \\\n --look-at 0,0,0",
            DVec3::Y,
            0.5,
        )
        .unwrap();
        assert_eq!(p.eye, DVec3::new(0.0, 0.0, 5.0));
        assert!((p.edge_fov_y(100) - 0.5).abs() < 1e-12);
        assert!(camera_from_command("pinhole render x.ray --eye 0,0,5", DVec3::Y, 0.5).is_err());
        assert!(camera_from_command("--eye 1,2 --look-at 0,0,0", DVec3::Y, 0.5).is_err());
        assert!(camera_from_command("--eye 'oops", DVec3::Y, 0.5).is_err());
        assert_eq!(
            shell_words(r#"a 'b c' "d\"e" f\ g"#).unwrap(),
            ["a", "b c", "d\"e", "f g"]
        );
    }

    #[test]
    fn orbit_keeps_the_pivot_in_place() {
        let mut fly = FlyCamera::new(level_camera(), &bounds(10.0));
        // A pivot off the view's centre.
        let pivot = DVec3::new(0.5, 0.8, 0.0);
        let c0 = fly.camera();
        let seen = |c: &Camera| {
            let d = pivot - c.eye;
            (d.length(), d.dot(c.towards), d.dot(c.right()), d.dot(c.up))
        };
        let before = seen(&c0);
        assert!(fly.orbit(pivot, 0.7, 0.3));
        let c1 = fly.camera();
        let after = seen(&c1);
        assert!((before.0 - after.0).abs() < 1e-9, "same distance");
        assert!((before.1 - after.1).abs() < 1e-9, "same place on screen");
        assert!((before.2 - after.2).abs() < 1e-9);
        assert!((before.3 - after.3).abs() < 1e-9);
        assert!((c1.eye - c0.eye).length() > 0.5, "the eye moved");
        // Level stays level: no roll about the view direction.
        assert!(c1.right().dot(fly.world_up()).abs() < 1e-9);
        // A full turn about the up axis comes back.
        let mut fly = FlyCamera::new(level_camera(), &bounds(10.0));
        for _ in 0..8 {
            fly.orbit(pivot, std::f64::consts::FRAC_PI_4, 0.0);
        }
        assert!((fly.camera().eye - c0.eye).length() < 1e-9);
    }

    #[test]
    fn dolly_and_pan() {
        let mut fly = FlyCamera::new(level_camera(), &bounds(10.0));
        let pivot = DVec3::new(0.0, 1.0, 0.0);
        let d0 = (fly.camera().eye - pivot).length();
        fly.dolly(pivot, 1.0);
        let d1 = (fly.camera().eye - pivot).length();
        assert!((d1 - d0 / 1.2).abs() < 1e-12);
        fly.dolly(pivot, -1.0);
        assert!(((fly.camera().eye - pivot).length() - d0).abs() < 1e-12);
        fly.dolly(pivot, 1e4);
        assert!(
            (fly.camera().eye - pivot).length() > 0.0,
            "never reaches the pivot"
        );
        let mut fly = FlyCamera::new(level_camera(), &bounds(10.0));
        let (e, t) = (fly.camera().eye, fly.camera().towards);
        fly.pan(1.0, 2.0);
        let c = fly.camera();
        assert!((c.eye - e - c.right() - c.up * 2.0).length() < 1e-12);
        assert_eq!(c.towards, t, "panning does not turn");
    }
}
