//! The messages of `docs/protocol.md` and their byte layout: encoding and decoding only, no
//! I/O. Every multi-byte number is little-endian; floats are IEEE 754. A decoder never
//! panics: bytes that are not a message give a [`WireError`] saying what was expected.

/// The protocol version this build speaks.
pub const VERSION: u32 = 1;
/// The two bytes every message starts with: `P`, `X`.
pub const MAGIC: [u8; 2] = *b"PX";
/// Bytes of a message header: magic, type (u16), body length (u32).
pub const HEADER: usize = 8;
/// The largest body a message may have (bytes).
pub const MAX_BODY: u32 = 256 << 20;

/// A message's type, the header's second field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u16)]
pub enum Kind {
    Hello = 0x01,
    Ready = 0x02,
    Frame = 0x10,
    Detections = 0x11,
    State = 0x20,
    Command = 0x21,
    Bye = 0x7E,
    Error = 0x7F,
}

impl Kind {
    fn of(v: u16) -> Option<Kind> {
        Some(match v {
            0x01 => Kind::Hello,
            0x02 => Kind::Ready,
            0x10 => Kind::Frame,
            0x11 => Kind::Detections,
            0x20 => Kind::State,
            0x21 => Kind::Command,
            0x7E => Kind::Bye,
            0x7F => Kind::Error,
            _ => return None,
        })
    }

    /// The name `docs/protocol.md` gives it.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Hello => "HELLO",
            Kind::Ready => "READY",
            Kind::Frame => "FRAME",
            Kind::Detections => "DETECTIONS",
            Kind::State => "STATE",
            Kind::Command => "COMMAND",
            Kind::Bye => "BYE",
            Kind::Error => "ERROR",
        }
    }
}

/// Bytes that are not the message expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("bytes \"{}\" where a message header (\"PX\", type, length) was expected", .0.escape_ascii())]
    Magic([u8; 2]),
    #[error("message type 0x{0:04x}, which protocol {VERSION} does not have")]
    UnknownKind(u16),
    #[error("a {kind} message of {len} bytes (at most {MAX_BODY})")]
    TooLong { kind: &'static str, len: u32 },
    #[error("{got} where {expected} was expected")]
    Unexpected { expected: &'static str, got: &'static str },
    #[error("a {kind} body of {len} bytes, too short: {field} needs bytes {at}..{end}")]
    Short { kind: &'static str, len: usize, field: &'static str, at: usize, end: usize },
    #[error("a {kind} body of {len} bytes where its fields take {used}")]
    Trailing { kind: &'static str, len: usize, used: usize },
    #[error("{kind}: {why}")]
    Invalid { kind: &'static str, why: String },
}

/// A message header, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub kind: Kind,
    pub len: u32,
}

/// Reads a header from its 8 bytes.
pub fn header(b: [u8; HEADER]) -> Result<Header, WireError> {
    if b[..2] != MAGIC {
        return Err(WireError::Magic([b[0], b[1]]));
    }
    let k = u16::from_le_bytes([b[2], b[3]]);
    let kind = Kind::of(k).ok_or(WireError::UnknownKind(k))?;
    let len = u32::from_le_bytes([b[4], b[5], b[6], b[7]]);
    if len > MAX_BODY {
        return Err(WireError::TooLong { kind: kind.name(), len });
    }
    Ok(Header { kind, len })
}

/// A whole message: header and body.
pub fn message(kind: Kind, body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER + body.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&(kind as u16).to_le_bytes());
    out.extend_from_slice(&(body.len() as u32).to_le_bytes());
    out.extend_from_slice(body);
    out
}

/// The image format a client asks for in READY.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// No images (a controller that needs none).
    None = 0,
    /// One byte a pixel: the grey levels block matching reads (BT.601 luma).
    Grey = 1,
    /// Three bytes a pixel, R, G, B.
    Rgb = 2,
}

impl Format {
    /// Bytes per pixel.
    pub fn channels(self) -> usize {
        self as usize
    }
}

/// Who the client is to the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Detector = 1,
    Controller = 2,
}

/// READY: the client's answer to HELLO.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ready {
    pub version: u32,
    pub format: Format,
    pub name: String,
}

/// One detected object as a detector reports it (DETECTIONS).
#[derive(Debug, Clone, PartialEq)]
pub struct WireObject {
    pub label: u16,
    pub class: u8,
    pub obstacle: bool,
    /// Depth (m), None for NaN.
    pub depth: Option<f32>,
    pub closing_speed: Option<f32>,
    /// `[x0, y0, x1, y1]`, half-open pixels.
    pub bbox: Option<[u32; 4]>,
    /// The paper's five points: centroid, min x, max x, min y, max y — `(x, y, depth)`.
    pub keypoints: Option<[(f32, f32, Option<f32>); 5]>,
}

/// DETECTIONS: a detector's answer to FRAME.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WireDetections {
    pub frame: u64,
    /// One u16 label a pixel (0: none), when the client sends one.
    pub labels: Option<Vec<u16>>,
    /// One byte a pixel (non-zero: obstacle), when the client sends one.
    pub mask: Option<Vec<u8>>,
    pub objects: Vec<WireObject>,
}

/// One object as a controller is told it (STATE): the detector's report, the points in the
/// robot frame.
#[derive(Debug, Clone, PartialEq)]
pub struct StateObject {
    pub label: u16,
    pub class: u8,
    pub obstacle: bool,
    pub unmeasured: bool,
    pub depth: Option<f32>,
    pub closing_speed: Option<f32>,
    /// The five keypoints in the robot frame (x forward, y left, z up; m), None without depth.
    pub points: [Option<[f32; 3]>; 5],
}

/// STATE: what a controller is told on each processed frame.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    pub frame: u64,
    pub time: f64,
    pub speed: f32,
    /// x, y (m) and yaw (rad) in the world.
    pub pose: [f32; 3],
    pub objects: Vec<StateObject>,
}

/// Writes fields in the protocol's byte order.
#[derive(Default)]
pub struct Writer(pub Vec<u8>);

impl Writer {
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A number or NaN for none.
    pub fn opt(&mut self, v: Option<f32>) -> &mut Self {
        self.f32(v.unwrap_or(f32::NAN))
    }
    /// A string: u16 length, then UTF-8 (cut to 65,535 bytes).
    pub fn str(&mut self, s: &str) -> &mut Self {
        let mut end = s.len().min(u16::MAX as usize);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        self.u16(end as u16);
        self.0.extend_from_slice(&s.as_bytes()[..end]);
        self
    }
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.0.extend_from_slice(b);
        self
    }
}

impl Writer {
    /// The message whose body was written after the [`HEADER`] bytes `frame_head` left free.
    pub fn finish(mut self, kind: Kind) -> Vec<u8> {
        let len = (self.0.len() - HEADER) as u32;
        self.0[..2].copy_from_slice(&MAGIC);
        self.0[2..4].copy_from_slice(&(kind as u16).to_le_bytes());
        self.0[4..8].copy_from_slice(&len.to_le_bytes());
        self.0
    }
}

/// Reads fields of one message's body in order, naming what is short.
pub struct Reader<'a> {
    kind: &'static str,
    body: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    pub fn new(kind: Kind, body: &'a [u8]) -> Reader<'a> {
        Reader { kind: kind.name(), body, at: 0 }
    }
    pub fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], WireError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.body.len()).ok_or(WireError::Short {
            kind: self.kind,
            len: self.body.len(),
            field,
            at: self.at,
            end: self.at.saturating_add(n),
        })?;
        let b = &self.body[self.at..end];
        self.at = end;
        Ok(b)
    }
    fn array<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], WireError> {
        Ok(self.take(N, field)?.try_into().expect("N bytes"))
    }
    pub fn u8(&mut self, field: &'static str) -> Result<u8, WireError> {
        Ok(self.array::<1>(field)?[0])
    }
    pub fn u16(&mut self, field: &'static str) -> Result<u16, WireError> {
        Ok(u16::from_le_bytes(self.array(field)?))
    }
    pub fn u32(&mut self, field: &'static str) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.array(field)?))
    }
    pub fn u64(&mut self, field: &'static str) -> Result<u64, WireError> {
        Ok(u64::from_le_bytes(self.array(field)?))
    }
    pub fn f32(&mut self, field: &'static str) -> Result<f32, WireError> {
        Ok(f32::from_le_bytes(self.array(field)?))
    }
    pub fn f64(&mut self, field: &'static str) -> Result<f64, WireError> {
        Ok(f64::from_le_bytes(self.array(field)?))
    }
    /// A number, None for NaN.
    pub fn opt(&mut self, field: &'static str) -> Result<Option<f32>, WireError> {
        let v = self.f32(field)?;
        Ok((!v.is_nan()).then_some(v))
    }
    pub fn str(&mut self, field: &'static str) -> Result<String, WireError> {
        let n = self.u16(field)? as usize;
        let b = self.take(n, field)?;
        std::str::from_utf8(b).map(str::to_owned).map_err(|_| self.invalid(format!("{field} is not UTF-8")))
    }
    pub fn invalid(&self, why: String) -> WireError {
        WireError::Invalid { kind: self.kind, why }
    }
    /// Every byte was read.
    pub fn end(self) -> Result<(), WireError> {
        if self.at == self.body.len() {
            Ok(())
        } else {
            Err(WireError::Trailing { kind: self.kind, len: self.body.len(), used: self.at })
        }
    }
}

/// HELLO: what Parallax tells a client of the run when it starts it.
pub fn hello(role: Role, run: &crate::RunInfo) -> Vec<u8> {
    let k = run.rig.intrinsics;
    let mut w = Writer::default();
    w.u32(VERSION).u8(role as u8).bytes(&[0; 3]).u64(run.seed).u32(k.width).u32(k.height);
    w.f32(k.fx).f32(k.fy).f32(k.cx).f32(k.cy).f32(run.rig.baseline).f32(k.doffs);
    w.f64(run.frame_period_s).f64(run.latency_s);
    w.f32(run.threshold_m).f32(run.corridor_half_width).f32(run.decel);
    w.f32(run.camera_height_m).f32(run.pitch_rad).f32(run.front_m).str(&run.scene);
    message(Kind::Hello, &w.0)
}

impl Ready {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::default();
        w.u32(self.version).u8(self.format as u8).bytes(&[0; 3]).str(&self.name);
        message(Kind::Ready, &w.0)
    }

    /// READY's body. Its version is read first, so that a client of another version is told
    /// so, whatever follows.
    pub fn decode(body: &[u8]) -> Result<Ready, WireError> {
        let mut r = Reader::new(Kind::Ready, body);
        let version = r.u32("version")?;
        if version != VERSION {
            return Ok(Ready { version, format: Format::None, name: String::new() });
        }
        let format = match r.u8("format")? {
            0 => Format::None,
            1 => Format::Grey,
            2 => Format::Rgb,
            other => return Err(r.invalid(format!("format {other} (0: none, 1: grey, 2: rgb)"))),
        };
        r.take(3, "reserved")?;
        let name = r.str("name")?;
        r.end()?;
        Ok(Ready { version, format, name })
    }
}

/// FRAME's body up to its images, room left at the front for the header that
/// [`Writer::finish`] fills in (the images are copied once, into the message).
pub fn frame_head(frame: u64, time: f64, speed: f32, format: Format) -> Writer {
    let mut w = Writer(vec![0; HEADER]);
    w.u64(frame).f64(time).f32(speed).u8(format as u8).bytes(&[0; 3]);
    w
}

const OBSTACLE: u8 = 1;
const HAS_BOX: u8 = 2;
const HAS_KEYPOINTS: u8 = 4;
const UNMEASURED: u8 = 2;
const HAS_LABELS: u8 = 1;
const HAS_MASK: u8 = 2;

impl WireDetections {
    /// DETECTIONS's body for an image of `pixels` pixels.
    pub fn decode(body: &[u8], pixels: usize) -> Result<WireDetections, WireError> {
        let mut r = Reader::new(Kind::Detections, body);
        let frame = r.u64("frame")?;
        let flags = r.u8("flags")?;
        if flags & !(HAS_LABELS | HAS_MASK) != 0 {
            return Err(r.invalid(format!("flags 0x{flags:02x}: only bits 0 (labels) and 1 (mask) are defined")));
        }
        r.take(3, "reserved")?;
        let labels = if flags & HAS_LABELS != 0 {
            let n = pixels.checked_mul(2).ok_or_else(|| r.invalid("image too large".into()))?;
            Some(r.take(n, "labels")?.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect())
        } else {
            None
        };
        let mask = if flags & HAS_MASK != 0 { Some(r.take(pixels, "mask")?.to_vec()) } else { None };
        let n = r.u32("object count")?;
        // Each object takes at least 28 bytes: a count that cannot fit is garbage, not a reason to allocate.
        if n as usize > body.len() / 28 {
            return Err(r.invalid(format!("{n} objects in a body of {} bytes", body.len())));
        }
        let mut objects = Vec::with_capacity(n as usize);
        for _ in 0..n {
            let label = r.u16("object label")?;
            let class = r.u8("object class")?;
            let f = r.u8("object flags")?;
            if f & !(OBSTACLE | HAS_BOX | HAS_KEYPOINTS) != 0 {
                return Err(r.invalid(format!("object {label}: flags 0x{f:02x}: only bits 0 to 2 are defined")));
            }
            let depth = r.opt("object depth")?;
            let closing_speed = r.opt("object closing speed")?;
            let b = [r.u32("box x0")?, r.u32("box y0")?, r.u32("box x1")?, r.u32("box y1")?];
            let keypoints = if f & HAS_KEYPOINTS != 0 {
                let mut k = [(0.0, 0.0, None); 5];
                for p in &mut k {
                    *p = (r.f32("keypoint x")?, r.f32("keypoint y")?, r.opt("keypoint depth")?);
                }
                Some(k)
            } else {
                None
            };
            objects.push(WireObject {
                label,
                class,
                obstacle: f & OBSTACLE != 0,
                depth,
                closing_speed,
                bbox: (f & HAS_BOX != 0).then_some(b),
                keypoints,
            });
        }
        r.end()?;
        Ok(WireDetections { frame, labels, mask, objects })
    }

    /// The message a detector sends (clients in Rust, and the tests).
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::default();
        let flags = if self.labels.is_some() { HAS_LABELS } else { 0 } | if self.mask.is_some() { HAS_MASK } else { 0 };
        w.u64(self.frame).u8(flags).bytes(&[0; 3]);
        for l in self.labels.iter().flatten() {
            w.u16(*l);
        }
        if let Some(m) = &self.mask {
            w.bytes(m);
        }
        w.u32(self.objects.len() as u32);
        for o in &self.objects {
            let f = if o.obstacle { OBSTACLE } else { 0 }
                | if o.bbox.is_some() { HAS_BOX } else { 0 }
                | if o.keypoints.is_some() { HAS_KEYPOINTS } else { 0 };
            w.u16(o.label).u8(o.class).u8(f).opt(o.depth).opt(o.closing_speed);
            for v in o.bbox.unwrap_or_default() {
                w.u32(v);
            }
            for &(x, y, d) in o.keypoints.iter().flatten() {
                w.f32(x).f32(y).opt(d);
            }
        }
        message(Kind::Detections, &w.0)
    }
}

impl State {
    /// STATE up to its images (which follow when the client asked for a format).
    pub fn encode_head(&self) -> Writer {
        let mut w = Writer::default();
        w.u64(self.frame).f64(self.time).f32(self.speed).f32(self.pose[0]).f32(self.pose[1]).f32(self.pose[2]);
        w.u32(self.objects.len() as u32);
        for o in &self.objects {
            let f = if o.obstacle { OBSTACLE } else { 0 } | if o.unmeasured { UNMEASURED } else { 0 };
            w.u16(o.label).u8(o.class).u8(f).opt(o.depth).opt(o.closing_speed);
            for p in o.points {
                let p = p.map_or([None; 3], |p| p.map(Some));
                w.opt(p[0]).opt(p[1]).opt(p[2]);
            }
        }
        w
    }
}

/// COMMAND's body: the frame it answers, the brake, and the label of the object it brakes
/// for (0: none named).
pub fn decode_command(body: &[u8]) -> Result<(u64, bool, u16), WireError> {
    let mut r = Reader::new(Kind::Command, body);
    let frame = r.u64("frame")?;
    let brake = match r.u8("brake")? {
        0 => false,
        1 => true,
        other => return Err(r.invalid(format!("brake {other} (0: release, 1: brake)"))),
    };
    r.take(1, "reserved")?;
    let cause = r.u16("cause")?;
    r.end()?;
    Ok((frame, brake, cause))
}

/// A COMMAND message (clients in Rust, and the tests).
pub fn command(frame: u64, brake: bool, cause: u16) -> Vec<u8> {
    let mut w = Writer::default();
    w.u64(frame).u8(brake as u8).u8(0).u16(cause);
    message(Kind::Command, &w.0)
}

/// ERROR's body: the client's reason, one line.
pub fn decode_error(body: &[u8]) -> Result<String, WireError> {
    let mut r = Reader::new(Kind::Error, body);
    let s = r.str("message")?;
    r.end()?;
    Ok(s)
}

/// Any message a client sends, decoded as its header says (what the fuzz target drives):
/// `pixels` is the image size the run told the client.
pub fn decode_reply(bytes: &[u8], pixels: usize) -> Result<(), WireError> {
    let h = header(bytes.get(..HEADER).and_then(|b| b.try_into().ok()).ok_or(WireError::Short {
        kind: "header",
        len: bytes.len(),
        field: "header",
        at: 0,
        end: HEADER,
    })?)?;
    let body = &bytes[HEADER..];
    if body.len() != h.len as usize {
        return Err(WireError::Trailing { kind: h.kind.name(), len: body.len(), used: h.len as usize });
    }
    match h.kind {
        Kind::Ready => Ready::decode(body).map(drop),
        Kind::Detections => WireDetections::decode(body, pixels).map(drop),
        Kind::Command => decode_command(body).map(drop),
        Kind::Error => decode_error(body).map(drop),
        other => Err(WireError::Unexpected { expected: "a client's message", got: other.name() }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_header_is_magic_type_and_length() {
        let m = message(Kind::Command, &[1, 2, 3]);
        assert_eq!(m, [b'P', b'X', 0x21, 0, 3, 0, 0, 0, 1, 2, 3]);
        assert_eq!(header(m[..8].try_into().unwrap()), Ok(Header { kind: Kind::Command, len: 3 }));
        assert_eq!(header(*b"hello wo"), Err(WireError::Magic([b'h', b'e'])));
        assert_eq!(header(*b"PX\x33\x00\x00\x00\x00\x00"), Err(WireError::UnknownKind(0x33)));
        assert!(matches!(header(*b"PX\x11\x00\xff\xff\xff\xff"), Err(WireError::TooLong { .. })));
    }

    #[test]
    fn detections_read_back_as_written() {
        let d = WireDetections {
            frame: 7,
            labels: Some(vec![0, 1, 1, 2]),
            mask: Some(vec![0, 255, 255, 0]),
            objects: vec![
                WireObject {
                    label: 1,
                    class: 3,
                    obstacle: true,
                    depth: Some(2.0),
                    closing_speed: None,
                    bbox: Some([1, 0, 3, 1]),
                    keypoints: Some([(1.5, 0.0, Some(2.0)); 5]),
                },
                WireObject {
                    label: 2,
                    class: 0,
                    obstacle: false,
                    depth: None,
                    closing_speed: Some(1.0),
                    bbox: None,
                    keypoints: None,
                },
            ],
        };
        let m = d.encode();
        assert_eq!(WireDetections::decode(&m[HEADER..], 4), Ok(d));
        assert!(decode_reply(&m, 4).is_ok());
        // Read for an image of another size, the fields no longer fit.
        assert!(WireDetections::decode(&m[HEADER..], 5).is_err());
        assert!(WireDetections::decode(&m[HEADER..], 3).is_err());
    }

    #[test]
    fn another_version_reads_as_its_number() {
        let r = Ready { version: 2, format: Format::Rgb, name: "x".into() }.encode();
        assert_eq!(Ready::decode(&r[HEADER..]).unwrap().version, 2);
        let ok = Ready { version: VERSION, format: Format::Grey, name: "opencv".into() };
        assert_eq!(Ready::decode(&ok.encode()[HEADER..]), Ok(ok));
    }

    proptest! {
        /// The decoder of everything a client may send gives an error, never a panic.
        #[test]
        fn any_bytes_decode_or_fail_cleanly(bytes in proptest::collection::vec(any::<u8>(), 0..200), pixels in 0usize..64) {
            let _ = decode_reply(&bytes, pixels);
            // What decodes is made into the loop's types without a panic too.
            if let Ok(d) = WireDetections::decode(&bytes, pixels) {
                let k = parallax_types::Intrinsics { width: pixels as u32, height: 1, fx: 50.0, fy: 50.0, cx: 0.0, cy: 0.0, doffs: 0.0 };
                let _ = crate::percept(d, &k, 0.1);
            }
            let mut framed = message(Kind::Detections, &bytes);
            let _ = decode_reply(&framed, pixels);
            framed[2] = 0x21;
            let _ = decode_reply(&framed, pixels);
        }
    }
}
