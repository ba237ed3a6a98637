//! The one fingerprint of a resolved scene, for what must be run again on
//! the same scene or not at all: a study's shards and their `--resume`, a
//! controller's checkpoint of what it learned. SHA-256 over a line that
//! says what it fingerprints and the scene as a TOML table (every key
//! spelled out, in order: two scenes that resolve alike fingerprint alike,
//! however their files were written), cut to 16 hex digits. It tells scenes
//! apart; it is no defence against a forged file.

use super::{Scene, SceneError};
use sha2::{Digest, Sha256};

/// A fingerprint being taken: the scene's, then what [`Fingerprint::add`] adds.
pub struct Fingerprint(Sha256);

impl Fingerprint {
    /// Start the fingerprint of `scene` for `purpose` (a line of its own,
    /// so that a study of a scene does not fingerprint as the scene).
    pub fn of(purpose: &str, scene: &Scene) -> Result<Self, SceneError> {
        let text = toml::to_string(&scene.to_table()?).map_err(|e| SceneError::Key {
            origin: "scene".into(),
            key: String::new(),
            message: e.to_string(),
        })?;
        let mut hash = Sha256::new();
        hash.update(purpose.as_bytes());
        hash.update(b"\n");
        hash.update(text.as_bytes());
        Ok(Self(hash))
    }

    /// Take `text` into it too (a study's grid).
    pub fn add(&mut self, text: &str) {
        self.0.update(text.as_bytes());
    }

    /// The fingerprint: the first 8 bytes of the hash, as 16 hex digits.
    pub fn hex(self) -> String {
        self.0.finalize()[..8].iter().map(|b| format!("{b:02x}")).collect()
    }
}

impl Scene {
    /// The scene's own fingerprint (a controller's checkpoint is for it).
    pub fn fingerprint(&self) -> Result<String, SceneError> {
        Fingerprint::of("balloon scene 1", self).map(Fingerprint::hex)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_that_resolve_alike_fingerprint_alike_and_others_not() {
        let a = Scene::builtin(&[]).unwrap();
        let b = Scene::from_toml("# the built-in scene, as a file\n", "b", &[]).unwrap();
        let c = Scene::builtin(&["control.kp=3".into()]).unwrap();
        let (fa, fb, fc) = (
            a.fingerprint().unwrap(),
            b.fingerprint().unwrap(),
            c.fingerprint().unwrap(),
        );
        assert_eq!(fa, fb);
        assert_ne!(fa, fc);
        assert_eq!(fa.len(), 16);
        assert!(fa.chars().all(|c| c.is_ascii_hexdigit()));
        let study = Fingerprint::of("balloon study 1", &a).unwrap().hex();
        assert_ne!(study, fa, "a study of the scene is not the scene");
    }
}
