//! CSV files of the bench harness and of `palpate simulate --csv`: written through the
//! `csv` crate, so a field holding a comma or a quote (a setting named `20 substeps,
//! 1 iter`, a setup named `springs, symplectic Euler`) is quoted, and every row has the
//! header's number of fields (a row of another length is an error, not a broken file).

use anyhow::Context;
use std::path::{Path, PathBuf};

/// A CSV file being written: a header, then rows of as many fields.
pub struct Table {
    w: csv::Writer<std::io::BufWriter<std::fs::File>>,
    path: PathBuf,
}

impl Table {
    /// Creates `path` (and its folder) and writes the header, given as column names
    /// separated by commas (`"t,fx,fy"`).
    pub fn create(path: &Path, header: &str) -> anyhow::Result<Table> {
        if let Some(d) = path.parent() {
            if !d.as_os_str().is_empty() {
                std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            }
        }
        let file =
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut t = Table {
            w: csv::Writer::from_writer(std::io::BufWriter::new(file)),
            path: path.to_path_buf(),
        };
        t.row(header.split(','))?;
        Ok(t)
    }

    /// Writes one row; it must have as many fields as the header.
    pub fn row<I, S>(&mut self, fields: I) -> anyhow::Result<()>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<[u8]>,
    {
        self.w
            .write_record(fields)
            .with_context(|| format!("writing {}", self.path.display()))
    }

    /// Flushes the file; call it and check it (dropping discards a late write error).
    pub fn finish(mut self) -> anyhow::Result<()> {
        self.w
            .flush()
            .with_context(|| format!("writing {}", self.path.display()))
    }
}
