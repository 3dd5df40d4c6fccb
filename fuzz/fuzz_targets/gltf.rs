//! Fuzz the `.gltf` reader: any bytes must give a scene or an error, never a panic, hang or OOM.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = pinhole::scene::Scene::from_bytes(Path::new("fuzz.gltf"), data);
});
