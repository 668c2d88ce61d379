//! The clip split of `models/train/split.toml`: which mocap clips no model trains on.
//!
//! A TOML file of `[[val]]` tables, each `clip = "source/file"` (relative to the shared data
//! folder), `reason = "..."` (why it was held out; the local model's evaluation groups clips
//! into motion types by it) and `role = "tune"` or `"report"` ([`Role`]). Every reader of the split (the priors' window export, the local
//! model's and the solver's evaluations) goes through [`Split::read`]: an unknown key, a missing
//! `clip`, a clip listed twice or an empty split is an error naming the file and the clip.

use std::path::Path;

/// One held-out clip.
#[derive(Clone, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitClip {
    /// Path relative to the shared data folder, e.g. `cmu_jump/09_06.txt`.
    pub clip: String,
    /// Why it was held out.
    #[serde(default)]
    pub reason: String,
    /// What the clip may be used for (module doc).
    pub role: Role,
}

/// What a held-out clip may be used for. Every tuning step (weights, thresholds, the fusion's
/// settings, the confidence map) looks only at `tune` clips; the README's and the docs' numbers
/// come from `report` clips, which nothing is chosen on. (The models' training never sees
/// either: both are held out of it.)
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Tuning may look at it.
    Tune,
    /// Reported only.
    Report,
}

impl SplitClip {
    /// The clip's file name (`09_06.txt`).
    pub fn file_name(&self) -> &str {
        self.clip.rsplit('/').next().unwrap_or(&self.clip)
    }

    /// The motion type, from the reason by the first keyword found in this order: idle;
    /// dance/salsa; kick/karate/martial/cartwheel/handstand; fall/getting up;
    /// playground/swing/climb; jump/leap/hop; walk/run/jog; wash; else other.
    pub fn motion_type(&self) -> &'static str {
        let r = self.reason.to_lowercase();
        let groups: [(&[&str], &str); 8] = [
            (&["idle"], "idle standing"),
            (&["dance", "salsa"], "dance"),
            (
                &["kick", "karate", "martial", "cartwheel", "handstand"],
                "kicks, martial arts, acrobatics",
            ),
            (&["fall", "getting up"], "falls, getting up"),
            (&["playground", "swing", "climb"], "playground"),
            (&["jump", "leap", "hop"], "jumps"),
            (&["walk", "run", "jog"], "locomotion"),
            (&["wash"], "everyday arm motion"),
        ];
        groups
            .iter()
            .find(|(keys, _)| keys.iter().any(|k| r.contains(k)))
            .map_or("other", |(_, name)| name)
    }
}

/// The split file.
#[derive(Clone, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Split {
    /// The held-out clips, in file order.
    pub val: Vec<SplitClip>,
}

/// A split file that could not be used.
pub type SplitError = super::FileError;

impl Split {
    /// Reads and checks a split file.
    pub fn read(path: &Path) -> Result<Split, SplitError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| SplitError::new(&name, format!("cannot read: {e}")))?;
        Self::parse(&text, &name)
    }

    /// Parses the text of a split file; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Split, SplitError> {
        let err = |message: String| SplitError::new(file, message);
        let split: Split = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|r| text[..r.start.min(text.len())].matches('\n').count() + 1);
            match line {
                Some(l) => err(format!("line {l}: {}", e.message())),
                None => err(e.message().to_string()),
            }
        })?;
        if split.val.is_empty() {
            return Err(err("no [[val]] clip".into()));
        }
        for (i, c) in split.val.iter().enumerate() {
            if let Some(j) = split.val[..i].iter().position(|d| d.clip == c.clip) {
                return Err(err(format!(
                    "clip {:?} listed twice (entries {} and {})",
                    c.clip,
                    j + 1,
                    i + 1
                )));
            }
        }
        Ok(split)
    }

    /// The clip paths, in file order.
    pub fn clips(&self) -> impl Iterator<Item = &str> {
        self.val.iter().map(|c| c.clip.as_str())
    }

    /// The clip paths of one role, in file order.
    pub fn clips_of(&self, role: Role) -> impl Iterator<Item = &str> {
        self.val
            .iter()
            .filter(move |c| c.role == role)
            .map(|c| c.clip.as_str())
    }

    /// Whether a clip of this file name is held out.
    pub fn holds_file(&self, file_name: &str) -> bool {
        self.val.iter().any(|c| c.file_name() == file_name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_split_parses() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/train/split.toml");
        let s = Split::read(&p).unwrap();
        assert_eq!(s.val.len(), 25);
        assert!(s.holds_file("003_02.bvh"));
        let walk = s
            .val
            .iter()
            .find(|c| c.clip == "cmu_cc3/003_02.bvh")
            .unwrap();
        assert_eq!(walk.motion_type(), "locomotion");
        assert_eq!(walk.role, Role::Report);
        assert_eq!(s.clips_of(Role::Tune).count(), 14);
        assert_eq!(s.clips_of(Role::Report).count(), 11);
    }

    #[test]
    fn bad_splits_say_what_is_wrong() {
        let e = |t: &str| Split::parse(t, "s.toml").unwrap_err().to_string();
        assert_eq!(e(""), "s.toml: line 1: missing field `val`");
        assert_eq!(e("val = []"), "s.toml: no [[val]] clip");
        let unknown = e("[[val]]\nclip = \"a\"\nwhy = \"x\"");
        assert!(
            unknown.starts_with("s.toml: line 3: unknown field `why`"),
            "{unknown}"
        );
        assert!(e("[[val]]\nreason = \"x\"").contains("missing field `clip`"));
        assert_eq!(
            e("[[val]]\nclip = \"a/b\"\nrole = \"tune\"\n[[val]]\nclip = \"a/b\"\nrole = \"tune\""),
            "s.toml: clip \"a/b\" listed twice (entries 1 and 2)"
        );
        // Every clip says what it may be used for, in words the file's doc names.
        assert!(e("[[val]]\nclip = \"a/b\"").contains("missing field `role`"));
        let bad_role = e("[[val]]\nclip = \"a/b\"\nrole = \"train\"");
        assert!(bad_role.contains("unknown variant `train`"), "{bad_role}");
    }
}
