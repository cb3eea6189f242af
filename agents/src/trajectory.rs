//! Per-step tables (replayed trajectories, reference signals) written as CSV.
//!
//! A row is built field by field, so a caller formats each number the way its table
//! needs without collecting strings; `csv::Writer` does the quoting and checks that
//! every row has as many fields as the header.

use anyhow::{Context, Result};
use std::fmt::{self, Display, Write as _};
use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};

/// A number written with a fixed count of decimals, for tables whose precision is set
/// by what was measured (servo ticks, sample times) rather than by the float's bits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fixed {
    /// The number.
    pub value: f64,
    /// Decimals after the point.
    pub decimals: usize,
}

impl Fixed {
    /// `value` with `decimals` decimals.
    pub fn new(value: f64, decimals: usize) -> Self {
        Self { value, decimals }
    }
}

impl Display for Fixed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.*}", self.decimals, self.value)
    }
}

/// A CSV table written one row at a time.
pub struct TrajectoryWriter<W: io::Write> {
    csv: csv::Writer<W>,
    /// Where the table goes, for error messages.
    target: PathBuf,
    /// Reused for formatting each field, so a row allocates nothing once warm.
    cell: String,
}

impl TrajectoryWriter<File> {
    /// Creates (or truncates) the file at `path` and writes the header.
    pub fn create<H: AsRef<str>>(path: &Path, header: &[H]) -> Result<Self> {
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        Self::new(file, path, header)
    }
}

impl<W: io::Write> TrajectoryWriter<W> {
    /// A table on `out` (named `target` in errors), starting with `header`.
    pub fn new<H: AsRef<str>>(out: W, target: &Path, header: &[H]) -> Result<Self> {
        let mut w = Self { csv: csv::Writer::from_writer(out), target: target.to_path_buf(), cell: String::new() };
        let target = &w.target;
        w.csv.write_record(header.iter().map(|h| h.as_ref())).with_context(|| format!("writing {}", target.display()))?;
        Ok(w)
    }

    /// Appends one field to the current row, formatted by its `Display`.
    pub fn field(&mut self, value: impl Display) -> Result<()> {
        self.cell.clear();
        // Writing into a String cannot fail.
        let _ = write!(self.cell, "{value}");
        let target = &self.target;
        self.csv.write_field(&self.cell).with_context(|| format!("writing {}", target.display()))
    }

    /// Appends several fields to the current row.
    pub fn fields<T: Display>(&mut self, values: impl IntoIterator<Item = T>) -> Result<()> {
        values.into_iter().try_for_each(|v| self.field(v))
    }

    /// Ends the current row; an error if it has a different number of fields than the
    /// header.
    pub fn end_row(&mut self) -> Result<()> {
        let target = &self.target;
        self.csv.write_record(std::iter::empty::<&[u8]>()).with_context(|| format!("writing {}", target.display()))
    }

    /// Flushes the table and hands back the output.
    pub fn finish(self) -> Result<W> {
        let target = self.target;
        self.csv.into_inner().map_err(|e| anyhow::anyhow!("writing {}: {}", target.display(), e.error()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(header: &[&str], rows: &[&[f64]], decimals: Option<usize>) -> Result<String> {
        let mut w = TrajectoryWriter::new(Vec::new(), Path::new("test.csv"), header)?;
        for row in rows {
            match decimals {
                Some(d) => w.fields(row.iter().map(|&v| Fixed::new(v, d)))?,
                None => w.fields(row.iter())?,
            }
            w.end_row()?;
        }
        Ok(String::from_utf8(w.finish()?)?)
    }

    #[test]
    fn numbers_keep_their_display_form_and_rows_end_in_a_newline() {
        let s = table(&["t", "x"], &[&[0.1f32 as f64, 0.0], &[1e-7, -2.5]], None).unwrap();
        assert_eq!(s, "t,x\n0.10000000149011612,0\n0.0000001,-2.5\n");
    }

    #[test]
    fn fixed_decimals_round_and_pad() {
        let s = table(&["t", "cmd.a"], &[&[0.025, -0.000004], &[1.0, 1.234567]], Some(5)).unwrap();
        assert_eq!(s, "t,cmd.a\n0.02500,-0.00000\n1.00000,1.23457\n");
    }

    #[test]
    fn a_row_with_the_wrong_number_of_fields_is_an_error_naming_the_table() {
        let e = table(&["t", "x"], &[&[1.0]], None).unwrap_err();
        assert!(format!("{e:#}").contains("test.csv"), "{e:#}");
    }

    #[test]
    fn header_names_that_need_quoting_are_quoted() {
        let s = table(&["t", "a,b"], &[], None).unwrap();
        assert_eq!(s, "t,\"a,b\"\n");
    }
}
