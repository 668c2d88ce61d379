//! The headset tracker's VO datagram (ARCHITECTURE.md, "Inputs from the headset"): one UDP
//! datagram per pose, a JSON object
//!
//! ```text
//! {"t_ns": 1234567890, "p": [x, y, z], "q": [x, y, z, w], "map_id": 0, "state": "tracking"}
//! ```
//!
//! `t_ns` is the image time on `CLOCK_MONOTONIC` (an integer), `p` the camera position in the
//! VO's map (map units), `q` its orientation `[x, y, z, w]`, `map_id` the map's number (a new
//! one after every VO reset), `state` `"tracking"` or `"lost"`. Other keys are ignored (a tracker
//! may send more). `no_std`, no heap: parsed by serde-json-core straight into fixed arrays.
//!
//! Checks, each a [`DatagramError`] naming what failed: the bytes are one JSON object with
//! those keys and types; every number is finite; `t_ns` is not negative; the quaternion is
//! unit length within 1e-3 (it is renormalised); `state` is one of the two words.

use crate::{VoPose, VoState};
use core::fmt;

/// The JSON object as it arrives.
#[derive(serde::Deserialize)]
struct Wire<'a> {
    t_ns: i64,
    p: [f32; 3],
    q: [f32; 4],
    map_id: u32,
    state: &'a str,
}

/// Why a datagram was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DatagramError {
    /// Not a JSON object of the datagram's keys and types (serde-json-core's word for it).
    Json(&'static str),
    /// A number is NaN or infinite (JSON has neither, but a parser may overflow to one).
    NonFinite,
    /// `t_ns` is negative.
    NegativeTime,
    /// The quaternion is not unit length.
    NotUnitQuaternion,
    /// `state` is neither `tracking` nor `lost`.
    UnknownState,
}

impl fmt::Display for DatagramError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DatagramError::Json(why) => write!(f, "not a VO datagram: {why}"),
            DatagramError::NonFinite => f.write_str("a number is not finite"),
            DatagramError::NegativeTime => f.write_str("t_ns is negative"),
            DatagramError::NotUnitQuaternion => f.write_str("q is not a unit quaternion"),
            DatagramError::UnknownState => {
                f.write_str("state is neither \"tracking\" nor \"lost\"")
            }
        }
    }
}

impl core::error::Error for DatagramError {}

fn json_reason(e: serde_json_core::de::Error) -> &'static str {
    use serde_json_core::de::Error as E;
    match e {
        E::EofWhileParsingObject
        | E::EofWhileParsingList
        | E::EofWhileParsingValue
        | E::EofWhileParsingString
        | E::EofWhileParsingNumber => "it ends early",
        E::ExpectedColon
        | E::ExpectedListCommaOrEnd
        | E::ExpectedObjectCommaOrEnd
        | E::ExpectedSomeIdent
        | E::ExpectedSomeValue
        | E::KeyMustBeAString => "malformed JSON",
        E::InvalidNumber | E::InvalidType => "a value has the wrong type or length",
        E::TrailingCharacters => "bytes after the object",
        _ => "a key is missing or a value is malformed",
    }
}

/// Parses and checks one datagram.
pub fn parse_vo(bytes: &[u8]) -> Result<VoPose, DatagramError> {
    let (w, _) = serde_json_core::from_slice::<Wire<'_>>(bytes)
        .map_err(|e| DatagramError::Json(json_reason(e)))?;
    if !w.p.iter().chain(&w.q).all(|v| v.is_finite()) {
        return Err(DatagramError::NonFinite);
    }
    if w.t_ns < 0 {
        return Err(DatagramError::NegativeTime);
    }
    let n2: f32 = w.q.iter().map(|v| v * v).sum();
    if (n2 - 1.0).abs().partial_cmp(&2e-3) != Some(core::cmp::Ordering::Less) {
        return Err(DatagramError::NotUnitQuaternion);
    }
    let n = libm::sqrtf(n2);
    let state = match w.state {
        "tracking" => VoState::Tracking,
        "lost" => VoState::Lost,
        _ => return Err(DatagramError::UnknownState),
    };
    Ok(VoPose {
        t_ns: w.t_ns,
        p_map_cam: w.p,
        q_map_cam: w.q.map(|v| v / n),
        map_id: w.map_id,
        state,
    })
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    #[test]
    fn a_datagram_parses_and_bad_ones_say_why() {
        let ok = br#"{"t_ns": 1234567890, "p": [0.1, -2, 3e-1], "q": [0, 0, 0, 1], "map_id": 7, "state": "tracking", "extra": [1, 2]}"#;
        let v = parse_vo(ok).unwrap();
        assert_eq!(v.t_ns, 1_234_567_890);
        assert_eq!(v.p_map_cam, [0.1, -2.0, 0.3]);
        assert_eq!(v.q_map_cam, [0.0, 0.0, 0.0, 1.0]);
        assert_eq!((v.map_id, v.state), (7, VoState::Tracking));
        let lost = br#"{"t_ns":5,"p":[0,0,0],"q":[0,0,0.0006,1.0],"map_id":0,"state":"lost"}"#;
        let v = parse_vo(lost).unwrap();
        assert_eq!(v.state, VoState::Lost);
        let n: f32 = v.q_map_cam.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-6, "renormalised");
        let e = |b: &[u8]| parse_vo(b).unwrap_err();
        assert_eq!(e(b""), DatagramError::Json("it ends early"));
        assert!(matches!(e(b"garbage"), DatagramError::Json(_)));
        assert_eq!(
            e(br#"{"t_ns":1 "p"}"#),
            DatagramError::Json("malformed JSON")
        );
        assert!(matches!(
            e(br#"{"t_ns":1,"p":[0,0],"q":[0,0,0,1],"map_id":0,"state":"lost"}"#),
            DatagramError::Json(_)
        ));
        assert!(matches!(
            e(br#"{"t_ns":1.5,"p":[0,0,0],"q":[0,0,0,1],"map_id":0,"state":"lost"}"#),
            DatagramError::Json(_)
        ));
        assert!(matches!(
            e(br#"{"p":[0,0,0],"q":[0,0,0,1],"map_id":0,"state":"lost"}"#),
            DatagramError::Json(_)
        ));
        assert_eq!(
            e(br#"{"t_ns":-1,"p":[0,0,0],"q":[0,0,0,1],"map_id":0,"state":"lost"}"#),
            DatagramError::NegativeTime
        );
        assert_eq!(
            e(br#"{"t_ns":1,"p":[0,0,0],"q":[0,0,0,2],"map_id":0,"state":"lost"}"#),
            DatagramError::NotUnitQuaternion
        );
        assert_eq!(
            e(br#"{"t_ns":1,"p":[0,0,1e39],"q":[0,0,0,1],"map_id":0,"state":"lost"}"#),
            DatagramError::NonFinite
        );
        assert_eq!(
            e(br#"{"t_ns":1,"p":[0,0,0],"q":[0,0,0,1],"map_id":0,"state":"ok"}"#),
            DatagramError::UnknownState
        );
        assert_eq!(
            std::format!("{}", e(b"{")),
            "not a VO datagram: it ends early"
        );
    }
}
