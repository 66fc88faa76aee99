//! Helpers shared by the fuzz targets (`fuzz_targets/*.rs`, docs/fuzzing.md): the
//! multi-file input format of the graph target, the chunking of byte streams, and the
//! checksum fix-ups that let mutated frames past a CRC often enough to reach the
//! payload decoders.

/// Name of the first file of a graph bundle (the one loaded).
pub const MAIN: &str = "main.ron";

/// The line that starts another file of a bundle: `//@file NAME`. A RON comment, so
/// a bundle's first section is still a valid graph file on its own.
pub const FILE_MARK: &str = "//@file ";

/// The line that adds a command-line override: `//@param BLOCK.NAME=VALUE`.
pub const PARAM_MARK: &str = "//@param ";

/// A graph target input: in-memory files (the first is [`MAIN`]) and overrides.
#[derive(Debug, Default, PartialEq)]
pub struct Bundle {
    pub files: Vec<(String, String)>,
    pub params: Vec<String>,
}

/// Splits `text` into the files of a bundle. Lines starting with [`FILE_MARK`] open a
/// new file; lines starting with [`PARAM_MARK`] are overrides (kept in the file's
/// text too, as comments).
pub fn split_bundle(text: &str) -> Bundle {
    let mut b = Bundle::default();
    let mut name = MAIN.to_string();
    let mut cur = String::new();
    for line in text.split_inclusive('\n') {
        if let Some(rest) = line.strip_prefix(FILE_MARK) {
            b.files
                .push((std::mem::take(&mut name), std::mem::take(&mut cur)));
            name = rest.trim().to_string();
            continue;
        }
        if let Some(rest) = line.strip_prefix(PARAM_MARK) {
            b.params.push(rest.trim().to_string());
        }
        cur.push_str(line);
    }
    b.files.push((name, cur));
    b
}

/// Joins files into a bundle (the inverse of [`split_bundle`] for files whose lines
/// do not start with the marks).
pub fn join_bundle(files: &[(String, String)]) -> String {
    let mut out = String::new();
    for (i, (name, text)) in files.iter().enumerate() {
        if i > 0 {
            if !out.ends_with('\n') {
                out.push('\n');
            }
            out.push_str(FILE_MARK);
            out.push_str(name);
            out.push('\n');
        }
        out.push_str(text);
    }
    out
}

/// A small deterministic generator (xorshift64*) seeded from the input, for the
/// choices a target makes beside the data (chunk sizes, tick steps).
pub struct Choices(u64);

impl Choices {
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// A value in `lo..=hi`.
    pub fn range(&mut self, lo: usize, hi: usize) -> usize {
        lo + (self.next_u64() % (hi - lo + 1) as u64) as usize
    }
}

/// Cuts `data` into chunks of 1..=`max` bytes (sizes from `c`), as a serial driver
/// hands them over.
pub fn chunks<'a>(data: &'a [u8], max: usize, c: &mut Choices) -> Vec<&'a [u8]> {
    let mut out = Vec::new();
    let mut rest = data;
    while !rest.is_empty() {
        let n = c.range(1, max).min(rest.len());
        out.push(&rest[..n]);
        rest = &rest[n..];
    }
    out
}

/// The first byte as control bits and the rest as data (an empty input gives 0, []).
pub fn control(data: &[u8]) -> (u8, &[u8]) {
    match data.split_first() {
        Some((&c, rest)) => (c, rest),
        None => (0, &[]),
    }
}

/// Rewrites the CRC of every complete mixer-link frame candidate in `b`
/// (`0xA5 0x5A | type | len | !len | payload | CRC-16`), so that mutations of
/// headers and payloads reach the payload decoder. Length bytes are left as they are.
pub fn fix_mixer_crcs(b: &mut [u8]) {
    use dart_blocks::mixer_link::{CRC_LEN, HEADER_LEN, SYNC0, SYNC1, crc16};
    let mut i = 0;
    while i + HEADER_LEN <= b.len() {
        if b[i] == SYNC0 && b[i + 1] == SYNC1 {
            let total = HEADER_LEN + usize::from(b[i + 3]) + CRC_LEN;
            if i + total <= b.len() {
                let crc = crc16(&b[i + 2..i + total - CRC_LEN]);
                b[i + total - CRC_LEN..i + total].copy_from_slice(&crc.to_le_bytes());
                i += total;
                continue;
            }
        }
        i += 1;
    }
}

/// Rewrites the CRC of every complete MAVLink 1/2 frame candidate in `b` (with the
/// common dialect's CRC_EXTRA of its message id), as [`fix_mixer_crcs`] does.
pub fn fix_mavlink_crcs(b: &mut [u8]) {
    use mavlink::Message;
    use mavlink::dialects::common::MavMessage;
    let mut i = 0;
    while i + 3 <= b.len() {
        let (header, id) = match b[i] {
            0xFE if i + 6 <= b.len() => (6, u32::from(b[i + 5])),
            0xFD if i + 10 <= b.len() => {
                (10, u32::from_le_bytes([b[i + 7], b[i + 8], b[i + 9], 0]))
            }
            _ => {
                i += 1;
                continue;
            }
        };
        let sig = if b[i] == 0xFD && b[i + 2] & 1 != 0 {
            13
        } else {
            0
        };
        let crc_at = header + usize::from(b[i + 1]);
        let total = crc_at + 2 + sig;
        if i + total > b.len() {
            i += 1;
            continue;
        }
        let crc = mavlink::calculate_crc(&b[i + 1..i + crc_at], MavMessage::extra_crc(id));
        b[i + crc_at..i + crc_at + 2].copy_from_slice(&crc.to_le_bytes());
        i += total;
    }
}

/// Block kinds whose every release renders or detects in a full camera frame (tens of
/// ms): left out of the CSV target (their parameters are fuzzed by the graph target).
pub const CSV_SLOW_KINDS: &[&str] = &["camera_render", "marker_detector"];

/// The block kinds of the CSV target, sorted by name: its control byte indexes this.
pub fn csv_kinds(reg: &dart_framework::Registry) -> Vec<dart_framework::BlockSpec> {
    let mut v: Vec<_> = reg
        .iter()
        .filter(|s| !CSV_SLOW_KINDS.contains(&s.kind))
        .copied()
        .collect();
    v.sort_by_key(|s| s.kind);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundle_round_trip() {
        let files = vec![
            (MAIN.to_string(), "(include: [\"b.ron\"])\n".to_string()),
            ("b.ron".to_string(), "(blocks: {})".to_string()),
        ];
        let b = split_bundle(&join_bundle(&files));
        assert_eq!(b.files, files);
        assert!(b.params.is_empty());
    }

    #[test]
    fn params_are_collected() {
        let b = split_bundle("()\n//@param a.b=1\n");
        assert_eq!(b.params, vec!["a.b=1".to_string()]);
        assert_eq!(b.files.len(), 1);
    }

    #[test]
    fn chunks_cover_the_input() {
        let data: Vec<u8> = (0..200).map(|i| i as u8).collect();
        let mut c = Choices::new(7);
        let parts = chunks(&data, 64, &mut c);
        assert!(parts.iter().all(|p| (1..=64).contains(&p.len())));
        assert_eq!(parts.concat(), data);
    }

    #[test]
    fn mixer_crc_fix_makes_a_frame_decode() {
        use dart_blocks::mixer_link::{LinkDecoder, LinkMessage, encode};
        use dart_framework::msg::RcChannels;
        let rc = RcChannels {
            count: 4,
            us: [1500; 16],
            ..RcChannels::default()
        };
        let mut buf = [0u8; 64];
        let n = encode(&LinkMessage::Setpoints { seq: 3, rc }, &mut buf).unwrap();
        let mut frame = buf[..n].to_vec();
        frame[n - 1] ^= 0xFF; // break the CRC
        let mut d = LinkDecoder::new();
        let mut got = 0;
        d.push_bytes(&frame, |_| got += 1);
        assert_eq!(got, 0);
        fix_mixer_crcs(&mut frame);
        assert_eq!(frame, buf[..n]);
    }

    #[test]
    fn mavlink_crc_fix_restores_a_frame() {
        use mavlink::dialects::common::{HEARTBEAT_DATA, MavMessage};
        let mut out = Vec::new();
        let header = mavlink::MavHeader::default();
        mavlink::write_v2_msg(
            &mut out,
            header,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        )
        .unwrap();
        let good = out.clone();
        let n = out.len();
        out[n - 2] ^= 0x55;
        fix_mavlink_crcs(&mut out);
        assert_eq!(out, good);
        let mut v1 = Vec::new();
        mavlink::write_v1_msg(
            &mut v1,
            header,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        )
        .unwrap();
        // a changed payload byte: rejected, then accepted once its CRC is rewritten
        v1[7] ^= 1;
        let decoded = |b: &[u8]| {
            let mut d = dart_drivers::mav_link::MavDecoder::new();
            let mut got = Vec::new();
            d.push(b, 0, |m| got.push(m.msg));
            got
        };
        assert!(decoded(&v1).is_empty());
        fix_mavlink_crcs(&mut v1);
        match decoded(&v1).as_slice() {
            [MavMessage::HEARTBEAT(hb)] => assert_eq!(hb.custom_mode, 1 << 8),
            other => panic!("{other:?}"),
        }
    }
}
