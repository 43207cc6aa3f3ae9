//! The server's own recordings: opening one, its free space, and stopping it on a
//! failed write or a full disk.

use super::*;

/// A recording stops once its folder has less free space than this share of the space
/// needed to start one (`--min-free-mb`), so the file is closed whole before the disk
/// fills.
pub(super) const STOP_RECORDING_FREE_SHARE: u64 = 2;
/// A live recording's data reaches its file at least this often (wall time): half the
/// documented bound on what a SIGKILL loses (0.5 s), the other half for the writer thread's
/// own lag on a loaded machine.
pub const RECORDING_FLUSH_EVERY: Duration = Duration::from_millis(250);
/// How often (wall time) the loop checks the recording's free space.
pub(super) const STORAGE_CHECK_EVERY: Duration = Duration::from_millis(250);

/// The live stream's name in the viewer.
pub(super) fn live_about() -> About {
    About {
        name: "felis serve (live)".into(),
        experiment: None,
    }
}

/// A recording made through the API or `--record`.
pub(super) fn recording_about(name: &str) -> About {
    About {
        name: format!("felis serve: {name}"),
        experiment: None,
    }
}

/// An open recording: its name and its logger.
/// A recording in progress.
pub(super) struct Recording {
    pub(super) name: String,
    pub(super) path: std::path::PathBuf,
    pub(super) logger: Logger,
}

pub(super) fn open_recording(
    name: &str,
    path: &std::path::Path,
    sim: &Simulation,
    tracing: Tracing,
    min_free_bytes: u64,
) -> Result<Recording, CommandError> {
    let fail = |e: &dyn std::fmt::Display| {
        CommandError::Storage(format!("cannot record to {}: {e}", path.display()))
    };
    if path.exists() {
        return Err(CommandError::Conflict(format!(
            "a recording named `{name}` exists already"
        )));
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| fail(&e))?;
        let free = free_bytes(dir).map_err(|e| fail(&e))?;
        if free < min_free_bytes {
            return Err(fail(&format!(
                "only {} MB free, {} MB needed to start a recording",
                free >> 20,
                min_free_bytes >> 20
            )));
        }
    }
    // Probe writability first: rerun's file sink reports I/O errors only on its own thread.
    std::fs::File::create(path).map_err(|e| fail(&e))?;
    let rec = rerun_log::file_stream(
        path,
        &format!("felis-live-{name}"),
        Some(RECORDING_FLUSH_EVERY),
    )
    .map_err(|e| fail(&e))?;
    let logger = Logger::new(
        rec,
        sim.params(),
        sim.neuron_names(),
        tracing,
        &recording_about(name),
    )
    .map_err(|e| fail(&e))?;
    Ok(Recording {
        name: name.to_string(),
        path: path.to_path_buf(),
        logger,
    })
}

/// Bytes available to this user on the file system holding `dir`.
pub(super) fn free_bytes(dir: &std::path::Path) -> std::io::Result<u64> {
    let c = std::ffi::CString::new(dir.as_os_str().as_encoded_bytes())
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
    // SAFETY: `c` is a valid NUL-terminated path and `st` a plain-old-data out value.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(st.f_bavail as u64 * st.f_frsize as u64)
}

impl Loop {
    /// Stop the recording if its file could not be written or its folder runs short of
    /// space (see [`STOP_RECORDING_FREE_SHARE`]); true if it did. The reason goes to
    /// stderr, the state, the event stream, the list of recordings and the file's
    /// properties.
    pub(super) fn guard_storage(&mut self, events: &EventLog) -> bool {
        if self.storage_checked.elapsed() < STORAGE_CHECK_EVERY {
            return false;
        }
        self.storage_checked = Instant::now();
        let Some(path) = self.file_log.as_ref().map(|r| r.path.clone()) else {
            // Nothing to stop, but the SDK's messages are drained all the same: the channel
            // is unbounded, and a server may run for days without recording.
            self.sdk_errors.try_iter().for_each(drop);
            return false;
        };
        // The file sink names its file in its messages; errors about other sinks (another
        // server's recording, the live stream) are not this recording's.
        let shown = path.display().to_string();
        let failed = self
            .sdk_errors
            .try_iter()
            .find(|m| m.message.contains(&shown));
        let reserve = self.min_free_bytes / STOP_RECORDING_FREE_SHARE;
        let dir = path.parent().unwrap_or(std::path::Path::new("."));
        let reason = match (failed, free_bytes(dir)) {
            (Some(m), _) => format!("writing the file failed: {}", m.message),
            (None, Ok(free)) if free >= reserve => return false,
            (None, Ok(free)) => format!(
                "the recordings folder is nearly full ({} kB free, the reserve is {} kB)",
                free >> 10,
                reserve >> 10
            ),
            (None, Err(e)) => format!("the recordings folder cannot be read: {e}"),
        };
        let Some(Recording { name, logger, .. }) = self.file_log.take() else {
            return false;
        };
        let stopped = RecordingStopped {
            name,
            reason,
            t: self.sim.time(),
            step: self.sim.step_count(),
        };
        eprintln!(
            "felis: recording `{}` stopped at t = {:.3} s: {}",
            stopped.name, stopped.t, stopped.reason
        );
        logger.mark_stopped(&stopped.reason, stopped.t, stopped.step);
        // Flushed, then closed (footer written) when the stream drops.
        logger.flush();
        drop(logger);
        events.send(&LiveEvent::Server(ServerEvent::RecordingStopped(
            stopped.clone(),
        )));
        self.stopped
            .lock()
            .expect("not poisoned")
            .insert(stopped.name.clone(), stopped.clone());
        self.recording_stopped = Some(stopped);
        true
    }
}
