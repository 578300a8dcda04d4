//! Obtaining ONNX Runtime with no manual step.
//!
//! Order: `ORT_DYLIB_PATH` if set; else the cached copy in
//! `$PARALLAX_CACHE` (default `$XDG_CACHE_HOME/parallax` or `~/.cache/parallax`); else the
//! pinned PyPI wheel is fetched with `python3 -m pip download`, its SHA-256 checked, and the
//! shared library extracted into the cache. The process keeps one ONNX Runtime environment.

use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The ONNX Runtime release this build expects (ort's `api-31` needs ≥ 1.31).
pub const VERSION: &str = "1.32.0";
const WHEEL: &str = "onnxruntime-1.32.0-cp311-cp311-manylinux_2_28_x86_64.whl";
const WHEEL_SHA256: &str = "5a34fc4dfeb5a7b4a74c95dcba1e773d722abda720b474edf1b0c419dc6d163d";
const LIBRARY: &str = "libonnxruntime.so.1.32.0";

/// ONNX Runtime could not be made available. The message says how to fix it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("ONNX Runtime {VERSION}: {0}")]
pub struct RuntimeError(pub String);

fn cache_dir() -> PathBuf {
    if let Some(p) = std::env::var_os("PARALLAX_CACHE") {
        return PathBuf::from(p);
    }
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir);
    base.join("parallax")
}

/// Path of the ONNX Runtime shared library, fetching and caching it on first use.
pub fn library_path() -> Result<PathBuf, RuntimeError> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(RuntimeError(format!(
                "ORT_DYLIB_PATH={} is not a file: point it at {LIBRARY}, or unset it to fetch the pinned wheel",
                p.display()
            )))
        };
    }
    let dir = cache_dir().join(format!("onnxruntime-{VERSION}"));
    let lib = dir.join(LIBRARY);
    if lib.is_file() {
        return Ok(lib);
    }
    if !(cfg!(target_os = "linux") && cfg!(target_arch = "x86_64")) {
        return Err(RuntimeError(format!(
            "no pinned build for this platform: install ONNX Runtime {VERSION} and set ORT_DYLIB_PATH to its shared library"
        )));
    }
    fetch(&dir, &lib)?;
    Ok(lib)
}

fn fetch(dir: &Path, lib: &Path) -> Result<(), RuntimeError> {
    let fail =
        |what: String| RuntimeError(format!("{what}; or set ORT_DYLIB_PATH to an ONNX Runtime {VERSION} library"));
    std::fs::create_dir_all(dir).map_err(|e| fail(format!("cannot create cache {}: {e}", dir.display())))?;
    let download = dir.join(format!("download-{}", std::process::id()));
    let status = Command::new("python3")
        .args(["-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:"])
        .args(["--python-version", "3.11", "--implementation", "cp", "--abi", "cp311"])
        .args(["--platform", "manylinux_2_28_x86_64", "-d"])
        .arg(&download)
        .arg(format!("onnxruntime=={VERSION}"))
        .status()
        .map_err(|e| {
            fail(format!("cannot run `python3 -m pip` to fetch the pinned wheel ({e}): install python3 and pip"))
        })?;
    let wheel = download.join(WHEEL);
    if !status.success() || !wheel.is_file() {
        return Err(fail(format!("`pip download onnxruntime=={VERSION}` failed ({status}): check access to PyPI")));
    }
    let bytes = std::fs::read(&wheel).map_err(|e| fail(format!("cannot read {}: {e}", wheel.display())))?;
    let digest: String = Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
    if digest != WHEEL_SHA256 {
        return Err(fail(format!("{} has SHA-256 {digest}, expected {WHEEL_SHA256}: refusing it", wheel.display())));
    }
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| fail(format!("bad wheel: {e}")))?;
    let mut member = zip
        .by_name(&format!("onnxruntime/capi/{LIBRARY}"))
        .map_err(|e| fail(format!("wheel has no onnxruntime/capi/{LIBRARY}: {e}")))?;
    let mut data = Vec::new();
    member.read_to_end(&mut data).map_err(|e| fail(format!("cannot unpack {LIBRARY}: {e}")))?;
    // Write then rename, so a concurrent or interrupted fetch never leaves a torn library.
    let tmp = dir.join(format!("{LIBRARY}.{}.tmp", std::process::id()));
    std::fs::write(&tmp, &data).map_err(|e| fail(format!("cannot write {}: {e}", tmp.display())))?;
    std::fs::rename(&tmp, lib).map_err(|e| fail(format!("cannot install {}: {e}", lib.display())))?;
    let _ = std::fs::remove_dir_all(&download);
    Ok(())
}

/// The process's ONNX Runtime environment (created on first use).
pub fn environment() -> Result<&'static ort::environment::Environment, RuntimeError> {
    static ENV: OnceLock<Result<ort::environment::Environment, RuntimeError>> = OnceLock::new();
    ENV.get_or_init(|| {
        let path = library_path()?;
        let builder = ort::init_from(&path).map_err(|e| {
            RuntimeError(format!(
                "cannot load {}: {e}; set ORT_DYLIB_PATH to an ONNX Runtime {VERSION} library",
                path.display()
            ))
        })?;
        builder.with_name("parallax").build().map_err(|e| RuntimeError(format!("cannot start: {e}")))
    })
    .as_ref()
    .map_err(Clone::clone)
}
