//! One external process, spoken to over its stdin and stdout: started once per run, each
//! answer awaited at most the run's timeout, ended with BYE. Its stderr is the user's
//! terminal.
//!
//! Its stdin and stdout are one end of a Unix socket pair, not pipes: writing to a client
//! that has died then fails with an error (`send` with `MSG_NOSIGNAL`) instead of raising
//! SIGPIPE, which would end Parallax itself.

use crate::wire::{self, HEADER, Header, Kind, WireError};
use std::io::{Read, Write};
use std::os::fd::OwnedFd;
use std::os::unix::net::UnixStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// What one read gives: a message, the end of the process's output, bytes that are not a
/// message, or nothing before the deadline.
enum Incoming {
    Message(Header, Vec<u8>),
    Closed,
    Garbage(WireError),
    Late,
}

/// A running client.
pub struct Process {
    child: Child,
    /// Our end of the socket its stdin and stdout are; None once shut for writing.
    stdin: Option<UnixStream>,
    /// The same socket, read (with a timeout per read: no thread between us and the client).
    stdout: UnixStream,
    /// `detector` or `controller`.
    pub role: &'static str,
    /// The command as the user wrote it (for messages).
    pub program: String,
    pub timeout: Duration,
}

impl Process {
    /// Starts `command` (program, then arguments).
    pub fn spawn(command: &[String], role: &'static str, timeout: Duration) -> Result<Process, String> {
        let program = command.join(" ");
        let (exe, args) = command.split_first().ok_or_else(|| format!("the {role} command is empty"))?;
        let socket = |e: std::io::Error| format!("could not start the {role} `{program}`: a socket: {e}");
        let (ours, theirs) = UnixStream::pair().map_err(socket)?;
        // A whole 640×480 RGB pair fits in flight: one write, no wait on the client's reads.
        for s in [&ours, &theirs] {
            grow_buffers(s);
        }
        let theirs_out = theirs.try_clone().map_err(socket)?;
        let stdout = ours.try_clone().map_err(socket)?;
        // The command (holding the child's end) is dropped here: only the child keeps it open.
        let child = Command::new(exe)
            .args(args)
            .stdin(Stdio::from(OwnedFd::from(theirs)))
            .stdout(Stdio::from(OwnedFd::from(theirs_out)))
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| format!("could not start the {role} `{program}`: {e}"))?;
        Ok(Process { child, stdin: Some(ours), stdout, role, program, timeout })
    }

    /// Sends one message; `at` says where in the run (for the error).
    pub fn send(&mut self, bytes: &[u8], at: &str) -> Result<(), String> {
        let stdin = self.stdin.as_mut().expect("open until the end");
        if stdin.write_all(bytes).and_then(|_| stdin.flush()).is_err() {
            let ended = self.ended();
            return Err(format!("{at}: the {} `{}` {ended} before it was sent its message", self.role, self.program));
        }
        Ok(())
    }

    /// The next message, expected to be `expected` (an ERROR is the client giving up);
    /// with the wall-clock seconds it took.
    pub fn receive(&mut self, expected: Kind, at: &str) -> Result<(Vec<u8>, f64), String> {
        let t0 = Instant::now();
        let who = format!("the {} `{}`", self.role, self.program);
        let want = expected.name();
        match self.read(t0 + self.timeout) {
            Incoming::Message(h, body) if h.kind == expected => Ok((body, t0.elapsed().as_secs_f64())),
            Incoming::Message(h, body) if h.kind == Kind::Error => {
                let why = wire::decode_error(&body).unwrap_or_else(|e| format!("(an unreadable ERROR: {e})"));
                Err(format!("{at}: {who} reported an error instead of {want}: {why}"))
            }
            Incoming::Message(h, _) => Err(format!("{at}: {who} sent {} where {want} was expected", h.kind.name())),
            Incoming::Garbage(e) => {
                self.kill();
                Err(format!("{at}: {who} answered garbage where {want} was expected: {e}"))
            }
            Incoming::Closed => Err(format!("{at}: {who} {} where {want} was expected", self.ended())),
            Incoming::Late => {
                self.kill();
                Err(format!(
                    "{at}: {who} gave no {want} within {:.3} s (its timeout_s); it was stopped",
                    self.timeout.as_secs_f64()
                ))
            }
        }
    }

    /// The next message, read by `deadline`.
    fn read(&mut self, deadline: Instant) -> Incoming {
        let mut h = [0u8; HEADER];
        match read_full(&mut self.stdout, &mut h, deadline) {
            Err(late) => return late,
            Ok(0) => return Incoming::Closed,
            Ok(n) if n < HEADER => {
                return Incoming::Garbage(WireError::Short {
                    kind: "header",
                    len: n,
                    field: "header",
                    at: 0,
                    end: HEADER,
                });
            }
            Ok(_) => {}
        }
        let header = match wire::header(h) {
            Ok(header) => header,
            Err(e) => return Incoming::Garbage(e),
        };
        let mut body = vec![0u8; header.len as usize];
        match read_full(&mut self.stdout, &mut body, deadline) {
            Err(late) => late,
            Ok(n) if n == body.len() => Incoming::Message(header, body),
            Ok(_) => Incoming::Garbage(WireError::Short {
                kind: header.kind.name(),
                len: 0,
                field: "body (the process's output ended)",
                at: 0,
                end: header.len as usize,
            }),
        }
    }

    /// How the process ended (it closed its output or its input): its exit, waited for a
    /// moment.
    fn ended(&mut self) -> String {
        let deadline = Instant::now() + Duration::from_millis(500);
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) => return describe(status),
                Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
                _ => {
                    self.kill();
                    return "closed its output, still running (it was stopped)".into();
                }
            }
        }
    }

    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// The end of the run: BYE, then its input closed; a process that has not exited within
    /// its timeout is stopped.
    pub fn finish(&mut self) {
        if let Some(mut stdin) = self.stdin.take() {
            let _ = stdin.write_all(&wire::message(Kind::Bye, &[])).and_then(|_| stdin.flush());
            let _ = stdin.shutdown(std::net::Shutdown::Write);
        }
        let deadline = Instant::now() + self.timeout;
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        self.kill();
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        self.finish();
    }
}

/// Socket buffers of 4 MiB each way (the kernel may cap them; then they stay smaller).
fn grow_buffers(s: &UnixStream) {
    use std::os::fd::AsRawFd;
    let size: libc::c_int = 4 << 20;
    for option in [libc::SO_SNDBUF, libc::SO_RCVBUF] {
        // SAFETY: a valid socket descriptor, and a pointer to a c_int with its size.
        unsafe {
            libc::setsockopt(
                s.as_raw_fd(),
                libc::SOL_SOCKET,
                option,
                (&size as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            );
        }
    }
}

/// Reads until `buf` is full or the stream ends: the bytes read; [`Incoming::Late`] (or
/// [`Incoming::Closed`] on a read error) when `deadline` passes first.
fn read_full(r: &mut UnixStream, buf: &mut [u8], deadline: Instant) -> Result<usize, Incoming> {
    let mut n = 0;
    while n < buf.len() {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() || r.set_read_timeout(Some(left)).is_err() {
            return Err(Incoming::Late);
        }
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                return Err(Incoming::Late);
            }
            Err(_) => return Err(Incoming::Closed),
        }
    }
    Ok(n)
}

/// "exited with code 1", "was killed by signal 11 (SIGSEGV)".
fn describe(status: std::process::ExitStatus) -> String {
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(sig) = status.signal() {
            let name = match sig {
                6 => " (SIGABRT)",
                9 => " (SIGKILL)",
                11 => " (SIGSEGV)",
                15 => " (SIGTERM)",
                _ => "",
            };
            return format!("was killed by signal {sig}{name}");
        }
    }
    match status.code() {
        Some(c) => format!("exited with code {c}"),
        None => "exited".into(),
    }
}
