//! `balloon scene`: the scene as it will run, every key spelled out.
//!
//! A peer written in another language (`examples/python_plant.py`) reads this
//! instead of re-implementing the defaults and the overrides.

use super::{load_scene, SceneArgs};
use crate::exit;

pub fn run(args: &SceneArgs) -> u8 {
    let scene = match load_scene(args) {
        Ok(s) => s,
        Err(code) => return code,
    };
    match toml::to_string(&scene) {
        Ok(text) => {
            print!("{text}");
            exit::OK
        }
        Err(e) => super::fail(format!("cannot write the scene as TOML: {e}"), exit::INTERNAL),
    }
}
