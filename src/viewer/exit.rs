//! Leaving quietly: a window destroyed from outside, and Ctrl+C.
//!
//! **A destroyed window.** When another client destroys the window (`xdotool windowclose`, a
//! crashed window manager), winit 0.30's X11 backend does not report it as a close: the next
//! frame, egui-winit asks the window for its position (`egui_winit::update_viewport_info` →
//! `Window::inner_position`) and winit unwraps the X server's `BadWindow` error
//! (`platform_impl/linux/x11/window.rs`, `inner_position_physical`). That panic unwinds out of
//! `eframe::run_native`, where [`run`](super::run) catches it. [`install_panic_hook`] keeps the
//! default hook from printing it with a backtrace and records it instead, so that the viewer can
//! treat it as the window being closed; every other panic is printed as before.
//!
//! **Ctrl+C.** SIGINT (and SIGTERM) set a flag; a small thread that each window starts sees it and
//! closes the window the ordinary way, so the viewer exits as if the window had been closed. A
//! second Ctrl+C before that exits at once.

use std::sync::Once;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Weak};
use std::time::Duration;

/// Set by the panic hook when winit panicked because the X11 window no longer exists.
static WINDOW_GONE: AtomicBool = AtomicBool::new(false);

/// Set by the SIGINT / SIGTERM handler.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// How often the interrupt watcher looks at the flag.
const WATCH_INTERVAL: Duration = Duration::from_millis(50);

/// Whether a panic with `message`, raised in `file`, is winit finding its X11 window destroyed
/// (an X11 `BadWindow` or `BadDrawable` error unwrapped inside winit).
pub fn is_window_gone(message: &str, file: &str) -> bool {
    let in_winit = file.contains("winit");
    let bad_window = message.contains("X11Error")
        && (message.contains("error_kind: Window") || message.contains("error_kind: Drawable"));
    in_winit && bad_window
}

/// Route panics through [`is_window_gone`] (once per process): those are recorded for
/// [`take_window_gone`] and not printed; the rest go to the hook that was there before.
pub fn install_panic_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let payload = info.payload();
            let message = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            let file = info.location().map_or("", |l| l.file());
            if is_window_gone(&message, file) {
                log::debug!("winit: the window is gone ({message})");
                WINDOW_GONE.store(true, Ordering::SeqCst);
            } else {
                previous(info);
            }
        }));
    });
}

/// Whether a window-gone panic happened since the last call.
pub fn take_window_gone() -> bool {
    WINDOW_GONE.swap(false, Ordering::SeqCst)
}

/// Whether Ctrl+C (or SIGTERM) arrived.
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

#[cfg(unix)]
extern "C" fn on_signal(_: libc::c_int) {
    // Only async-signal-safe work here: an atomic swap, and _exit on the second signal.
    if INTERRUPTED.swap(true, Ordering::SeqCst) {
        unsafe { libc::_exit(130) };
    }
}

/// Catch SIGINT and SIGTERM (once per process).
pub fn install_signal_handlers() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        #[cfg(unix)]
        unsafe {
            let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::signal(libc::SIGINT, handler);
            libc::signal(libc::SIGTERM, handler);
        }
    });
}

/// Close `ctx`'s window when an interrupt arrives, for as long as `alive` can be upgraded (the
/// window's lifetime).
pub fn watch_interrupts(ctx: egui::Context, alive: Weak<()>) {
    let spawned = std::thread::Builder::new()
        .name("interrupt watcher".into())
        .spawn(move || {
            while alive.upgrade().is_some() {
                if interrupted() {
                    ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                    ctx.request_repaint();
                    return;
                }
                std::thread::sleep(WATCH_INTERVAL);
            }
        });
    if let Err(e) = spawned {
        log::warn!("Ctrl+C will not close the window cleanly: {e}");
    }
}

/// What keeps a window's interrupt watcher running.
pub type Alive = Arc<()>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recognises_winit_bad_window() {
        // The message winit 0.30.13 panics with when the window was destroyed from outside.
        let m = "called `Result::unwrap()` on an `Err` value: X11(X11Error { error_kind: Window, \
                 error_code: 3, sequence: 426, bad_value: 2097154, minor_opcode: 0, \
                 major_opcode: 40, extension_name: None, request_name: \
                 Some(\"TranslateCoordinates\") })";
        let f = "/root/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f/winit-0.30.13/src/\
                 platform_impl/linux/x11/window.rs";
        assert!(is_window_gone(m, f));
        assert!(!is_window_gone(m, "src/viewer/mod.rs"), "not from winit");
        assert!(
            !is_window_gone("index out of bounds", f),
            "another winit panic"
        );
    }
}
