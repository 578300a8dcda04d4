//! Fuzzes everything Parallax reads from an external client (`docs/protocol.md`): the header,
//! every client message's body, and a DETECTIONS answer made into the loop's types for an
//! image of the size the first two bytes pick. Any bytes must give a value or an error — never
//! a panic, never an allocation the bytes do not pay for.
//!
//!     cargo +nightly fuzz run protocol_decoder -- -max_total_time=300
#![no_main]

use libfuzzer_sys::fuzz_target;
use parallax_external::wire;

fuzz_target!(|data: &[u8]| {
    let [a, b, rest @ ..] = data else { return };
    let (w, h) = (1 + (*a as u32 % 32), 1 + (*b as u32 % 32));
    let _ = wire::decode_reply(rest, (w * h) as usize);
    if let Ok(d) = wire::WireDetections::decode(rest, (w * h) as usize) {
        let k = parallax_types::Intrinsics { width: w, height: h, fx: 50.0, fy: 50.0, cx: 0.0, cy: 0.0, doffs: 0.0 };
        let _ = parallax_external::percept(d, &k, 0.1);
    }
});
