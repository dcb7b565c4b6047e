//! Palpate's stderr: the log (`tracing`) and the server's status lines, written by a
//! thread of their own so that a stderr nobody reads never stops the server.
//!
//! A pipe holds about 64 KiB. A supervisor, a test harness or a launch script that
//! starts `palpate serve` with its stderr piped and reads it only at the end (or a
//! terminal paused with Ctrl-S) fills it, and every later `write(2)` to it blocks.
//! Written in place, the first log line after that stopped the thread that wrote it:
//! the loop thread at its next status line, RustDDS's event loop at its next error,
//! and with it every reader, writer and handshake of the participant (seen in CI as a
//! secure rig that never matched: the secure server's ~60 KiB of RustDDS errors
//! filled the test's pipe in its third second). Here each line goes into a bounded
//! queue ([`LINES`] lines) that one worker thread (`palpate-stderr`) writes out; a
//! line that finds the queue full is dropped and counted ([`dropped_lines`], in
//! `serve --stats`), never waited for.
//!
//! [`init`] installs it and returns the log's writer and the guard that flushes
//! what is queued when it is dropped, for at most about a second. Without
//! [`init`] (the library used on its own, the tests) [`line`] writes to stderr in
//! place, ignoring a broken or closed stderr. [`error_chain`] is how an error and
//! its causes are said, once each.

use std::io::Write;
use std::sync::OnceLock;
use tracing_appender::non_blocking::{ErrorCounter, NonBlocking, NonBlockingBuilder, WorkerGuard};

/// Lines queued for stderr at most; one more is dropped and counted. At a status
/// line a second and the log's usual few lines, that is hours of a stderr that
/// nobody reads before anything is dropped, in at most a few tens of MB.
pub const LINES: usize = 100_000;

struct Console {
    writer: NonBlocking,
    dropped: ErrorCounter,
}

static CONSOLE: OnceLock<Console> = OnceLock::new();

/// Flushes the queued lines when dropped (waiting at most about a second for a
/// stderr that does not drain); keep it until the process ends.
pub struct Guard(#[allow(dead_code)] Option<WorkerGuard>);

/// Installs the off-thread stderr and returns its guard and the writer for the
/// log (`tracing_subscriber::fmt::layer().with_writer(..)`, as `main` does). A
/// second call returns an empty guard and a writer on the same queue.
pub fn init() -> (Guard, NonBlocking) {
    let mut guard = None;
    let c = CONSOLE.get_or_init(|| {
        let (writer, g) = NonBlockingBuilder::default()
            .lossy(true)
            .buffered_lines_limit(LINES)
            .thread_name("palpate-stderr")
            .finish(std::io::stderr());
        guard = Some(g);
        Console {
            dropped: writer.error_counter(),
            writer,
        }
    });
    (Guard(guard), c.writer.clone())
}

/// Writes one line (a newline is added) to stderr: queued when [`init`] ran, in place
/// otherwise; never blocks on a full queue, never fails.
pub fn line(text: &str) {
    match CONSOLE.get() {
        Some(c) => {
            let mut bytes = Vec::with_capacity(text.len() + 1);
            bytes.extend_from_slice(text.as_bytes());
            bytes.push(b'\n');
            // One write, so one queued line: the worker writes it whole.
            let _ = c.writer.clone().write(&bytes);
        }
        None => {
            let _ = writeln!(std::io::stderr(), "{text}");
        }
    }
}

/// Lines dropped because the queue was full (a stderr that stopped draining); 0
/// without [`init`].
pub fn dropped_lines() -> usize {
    CONSOLE.get().map_or(0, |c| c.dropped.dropped_lines())
}

/// An error with its causes, joined by ": ", each cause left out that the text
/// before it already holds: Palpate's file errors say `PATH: CAUSE` and also hand
/// CAUSE on as their source, so the plain chain said it twice ("x.msh: No such
/// file or directory (os error 2): No such file or directory (os error 2)"). For
/// `main`'s last word and a recording's error.
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        let t = c.to_string();
        if !s.contains(&t) {
            s.push_str(": ");
            s.push_str(&t);
        }
        cur = c.source();
    }
    s
}
