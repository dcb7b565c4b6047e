//! `palpate mcap info FILE`: channels with their types and counts, duration,
//! attachments and metadata, for complete and truncated files alike, in one pass of
//! bounded memory (messages are counted, not kept).

use super::read::{scan_file, ReadError};
use std::fmt::Write;
use std::path::Path;

/// The report as text.
pub fn info(path: &Path) -> Result<String, ReadError> {
    let (c, counts) = scan_file(path)?;
    let mut s = String::new();
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let _ = writeln!(
        s,
        "file:      {} ({:.2} MB)",
        path.display(),
        size as f64 / 1e6
    );
    let _ = writeln!(s, "profile:   {}   library: {}", c.profile, c.library);
    let _ = writeln!(
        s,
        "state:     {}",
        match (&c.stopped, c.complete) {
            (None, true) => "complete (summary and footer)".to_string(),
            (None, false) => "no footer: cut short (palpate mcap recover IN OUT indexes it)".into(),
            (Some(e), _) => format!(
                "damaged after {} messages ({e}); palpate mcap recover IN OUT keeps what is before",
                counts.messages
            ),
        }
    );
    if let Some((t0, t1)) = counts.log_times {
        let _ = writeln!(
            s,
            "duration:  {:.3} s ({} messages)",
            (t1 - t0) as f64 * 1e-9,
            counts.messages
        );
    } else {
        let _ = writeln!(s, "duration:  0 s (no messages)");
    }
    let _ = writeln!(s, "channels:");
    for (id, ch) in &c.channels {
        let (n, bytes) = counts.per_channel.get(id).copied().unwrap_or_default();
        let _ = writeln!(
            s,
            "  {:>3}  {:<34} {:<38} {:>8} msgs {:>10.1} kB  ({})",
            id,
            ch.topic,
            c.type_of(*id),
            n,
            bytes as f64 / 1e3,
            ch.encoding
        );
    }
    let _ = writeln!(s, "attachments:");
    for a in &c.attachments {
        let _ = writeln!(
            s,
            "  {:<40} {:<26} {:>9} bytes",
            a.name,
            a.media_type,
            a.data.len()
        );
    }
    for (name, m) in &c.metadata {
        let _ = writeln!(s, "metadata '{name}':");
        for (k, v) in m {
            let v = if v.len() > 100 {
                format!(
                    "{}...",
                    &v[..v.char_indices().nth(100).map(|(i, _)| i).unwrap_or(v.len())]
                )
            } else {
                v.clone()
            };
            let _ = writeln!(s, "  {k}: {v}");
        }
    }
    Ok(s)
}
