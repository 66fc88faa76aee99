//! The records of an MCAP file one by one, in file order, with the damage checks of
//! [`Log::parse`](super::Log::parse) (every length checked against the file before
//! anything is allocated, chunk CRCs verified). The log tools (`dart log info`,
//! `export`, `plot`, `merge`) stream through it instead of holding every message.

use mcap::records::Record;
use std::collections::BTreeMap;

/// An iterator over the records of an MCAP file held in memory; a damaged file ends it
/// with one `Err`.
pub struct Records<'a> {
    reader: mcap::sans_io::LinearReader,
    rest: &'a [u8],
    done: bool,
    /// Bytes of the file handed to the reader so far (for progress bars).
    pub consumed: usize,
}

/// Iterates the records of `buf`, an MCAP file. Fails at once on a file that is not
/// MCAP or whose record lengths do not fit the file.
pub fn records(buf: &[u8]) -> Result<Records<'_>, String> {
    super::prevalidate(buf)?;
    let limit = buf.len().saturating_mul(300).clamp(1 << 16, 256 << 20);
    let opts = mcap::sans_io::LinearReaderOptions::default()
        .with_record_length_limit(limit)
        .with_prevalidate_chunk_crcs(true);
    Ok(Records {
        reader: mcap::sans_io::LinearReader::new_with_options(opts),
        rest: buf,
        done: false,
        consumed: 0,
    })
}

impl Iterator for Records<'_> {
    type Item = Result<Record<'static>, String>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        loop {
            let event = match self.reader.next_event() {
                None => {
                    self.done = true;
                    return None;
                }
                Some(Err(e)) => {
                    self.done = true;
                    return Some(Err(format!("{e} (truncated or damaged file?)")));
                }
                Some(Ok(ev)) => ev,
            };
            match event {
                mcap::sans_io::LinearReadEvent::ReadRequest(need) => {
                    let n = need.min(self.rest.len());
                    self.reader.insert(n).copy_from_slice(&self.rest[..n]);
                    self.reader.notify_read(n);
                    self.rest = &self.rest[n..];
                    self.consumed += n;
                }
                mcap::sans_io::LinearReadEvent::Record { opcode, data } => {
                    return Some(match mcap::parse_record(opcode, data) {
                        Ok(r) => Ok(r.into_owned()),
                        Err(e) => {
                            self.done = true;
                            Err(format!("{e} (damaged record)"))
                        }
                    });
                }
            }
        }
    }
}

/// A metadata record: its name and key/value pairs.
pub type MetadataRecord = (String, BTreeMap<String, String>);

/// Every metadata record of a file, in file order (`dart`, `dart.platform`,
/// `dart.end`, and whatever else a writer added).
pub fn metadata(buf: &[u8]) -> Result<Vec<MetadataRecord>, String> {
    let mut out = Vec::new();
    for r in records(buf)? {
        if let Record::Metadata(m) = r? {
            out.push((m.name, m.metadata));
        }
    }
    Ok(out)
}
