//! The datagrams of the hardware-in-the-loop protocol (docs/hil.md): a 24-byte header
//! (magic, version, kind, session, sequence number, window), a payload, and a CRC-32
//! (IEEE 802.3, the polynomial of Ethernet and zlib) over both. Every field is
//! little-endian. A datagram that is too short, of another protocol or version, with a
//! bad CRC or an unknown kind is refused with the reason ([`Bad`]); the link counts it.

/// The first four bytes of every datagram.
pub const MAGIC: [u8; 4] = *b"DHIL";
/// The protocol version; a datagram of another version is dropped and counted.
pub const VERSION: u8 = 1;
/// Header bytes: magic 4, version 1, kind 1, reserved 2, session 4, seq 4, window 8.
pub const HEADER: usize = 24;
/// The CRC-32 trailer.
pub const CRC: usize = 4;
/// Largest data datagram (header, payload and CRC): fits the 1280-byte minimum MTU of
/// IPv6 with room for IP and UDP headers, so data never fragments.
pub const MAX_DATAGRAM: usize = 1200;
/// Largest handshake datagram (`Hello`, `Welcome`, `Refuse`: JSON, sent once; may be
/// IP-fragmented on a network, and is resent until answered).
pub const MAX_HANDSHAKE: usize = 65_000;
/// Bytes of a `Data` payload before the sample's bytes.
pub const DATA_HEADER: usize = 24;
/// Sample bytes per `Data` datagram: a 660x660 frame (435,600 bytes plus its header) is
/// 380 chunks.
pub const MAX_CHUNK: usize = MAX_DATAGRAM - HEADER - CRC - DATA_HEADER;
/// Largest sample (a chunk index is 16 bits).
pub const MAX_SAMPLE: usize = MAX_CHUNK * u16::MAX as usize;

/// What a datagram is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// Drone to server: who I am, my graph's wiring (JSON).
    Hello = 1,
    /// Server to drone: the plan of the session (JSON).
    Welcome = 2,
    /// One chunk of one sample of a window.
    Data = 3,
    /// A window's last datagram: how many samples it had, and whether the sender stops.
    End = 4,
    /// The receiver misses parts of a window: send them again.
    Nack = 5,
    /// The session is over.
    Bye = 6,
    /// The server refuses the session (UTF-8 text: why).
    Refuse = 7,
}

impl Kind {
    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            1 => Self::Hello,
            2 => Self::Welcome,
            3 => Self::Data,
            4 => Self::End,
            5 => Self::Nack,
            6 => Self::Bye,
            7 => Self::Refuse,
            _ => return None,
        })
    }
}

/// The fixed part of every datagram.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    pub kind: Kind,
    /// Chosen by the drone for one session; datagrams of another session are dropped.
    pub session: u32,
    /// Per sender, +1 per datagram sent (retransmissions included).
    pub seq: u32,
    /// The lockstep window the datagram belongs to (0 for the handshake).
    pub window: u64,
}

/// Why a datagram was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bad {
    /// Shorter than header and CRC, or a payload shorter than its kind needs.
    Truncated,
    /// Not this protocol (no `DHIL` magic).
    Magic,
    /// This protocol, another version.
    Version(u8),
    /// The CRC does not match (damaged on the way).
    Crc,
    /// A kind this version does not know.
    Kind(u8),
}

/// Appends one datagram to `out` (cleared first).
pub fn encode(h: &Header, payload: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&MAGIC);
    out.push(VERSION);
    out.push(h.kind as u8);
    out.extend_from_slice(&[0, 0]);
    out.extend_from_slice(&h.session.to_le_bytes());
    out.extend_from_slice(&h.seq.to_le_bytes());
    out.extend_from_slice(&h.window.to_le_bytes());
    out.extend_from_slice(payload);
    let crc = crc32fast::hash(out);
    out.extend_from_slice(&crc.to_le_bytes());
}

fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}
fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}
fn u64_at(b: &[u8], i: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[i..i + 8]);
    u64::from_le_bytes(a)
}

/// Checks and splits a received datagram into its header and payload.
pub fn decode(buf: &[u8]) -> Result<(Header, &[u8]), Bad> {
    if buf.len() >= 4 && buf[..4] != MAGIC {
        return Err(Bad::Magic);
    }
    if buf.len() < HEADER + CRC {
        return Err(Bad::Truncated);
    }
    if buf[4] != VERSION {
        return Err(Bad::Version(buf[4]));
    }
    let (body, crc) = buf.split_at(buf.len() - CRC);
    if crc32fast::hash(body) != u32_at(crc, 0) {
        return Err(Bad::Crc);
    }
    let kind = Kind::from_u8(buf[5]).ok_or(Bad::Kind(buf[5]))?;
    Ok((
        Header {
            kind,
            session: u32_at(body, 8),
            seq: u32_at(body, 12),
            window: u64_at(body, 16),
        },
        &body[HEADER..],
    ))
}

/// One chunk of one sample (`Kind::Data`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Data<'a> {
    /// The wire channel (an index into the session plan's lists).
    pub channel: u16,
    /// This chunk's index, and how many the sample has (1..=65535).
    pub chunk: u16,
    pub chunks: u16,
    /// The sample's index among the window's samples (0..End.samples).
    pub index: u32,
    /// The sample's total length, bytes.
    pub len: u32,
    /// The sample's publication tick, in the server's time base.
    pub tick: u64,
    pub bytes: &'a [u8],
}

impl Data<'_> {
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.channel.to_le_bytes());
        out.extend_from_slice(&self.chunk.to_le_bytes());
        out.extend_from_slice(&self.chunks.to_le_bytes());
        out.extend_from_slice(&[0, 0]);
        out.extend_from_slice(&self.index.to_le_bytes());
        out.extend_from_slice(&self.len.to_le_bytes());
        out.extend_from_slice(&self.tick.to_le_bytes());
        out.extend_from_slice(self.bytes);
    }

    /// A `Data` payload; its chunk must lie inside the sample it claims.
    pub fn decode(p: &[u8]) -> Result<Data<'_>, Bad> {
        if p.len() < DATA_HEADER {
            return Err(Bad::Truncated);
        }
        let d = Data {
            channel: u16_at(p, 0),
            chunk: u16_at(p, 2),
            chunks: u16_at(p, 4),
            index: u32_at(p, 8),
            len: u32_at(p, 12),
            tick: u64_at(p, 16),
            bytes: &p[DATA_HEADER..],
        };
        let expected = chunk_len(d.len as usize, d.chunk as usize);
        if d.chunks == 0
            || d.chunk >= d.chunks
            || chunk_count(d.len as usize) != d.chunks as usize
            || expected != Some(d.bytes.len())
        {
            return Err(Bad::Truncated);
        }
        Ok(d)
    }
}

/// Chunks of a sample of `len` bytes (an empty sample is one empty chunk).
pub fn chunk_count(len: usize) -> usize {
    len.div_ceil(MAX_CHUNK).max(1)
}

/// Bytes of chunk `i` of a sample of `len` bytes (None past its end).
pub fn chunk_len(len: usize, i: usize) -> Option<usize> {
    let start = i.checked_mul(MAX_CHUNK)?;
    if i >= chunk_count(len) {
        return None;
    }
    Some((len - start.min(len)).min(MAX_CHUNK))
}

/// `Kind::End`: the window's sample count, and whether the sender stops after it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct End {
    pub samples: u32,
    pub stop: bool,
}

impl End {
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.samples.to_le_bytes());
        out.extend_from_slice(&u32::from(self.stop).to_le_bytes());
    }
    pub fn decode(p: &[u8]) -> Result<Self, Bad> {
        if p.len() < 8 {
            return Err(Bad::Truncated);
        }
        Ok(Self {
            samples: u32_at(p, 0),
            stop: u32_at(p, 4) & 1 != 0,
        })
    }
}

/// `Kind::Nack`: the chunks missing of a window (`all`: the `End` is missing, so the
/// receiver does not know how many there are: send the whole window).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Nack {
    pub all: bool,
    pub missing: Vec<(u32, u16)>,
}

/// Most (sample, chunk) pairs one `Nack` lists; the rest follow in the next one.
pub const MAX_NACK: usize = (MAX_DATAGRAM - HEADER - CRC - 8) / 6;

impl Nack {
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&u32::from(self.all).to_le_bytes());
        let n = self.missing.len().min(MAX_NACK);
        out.extend_from_slice(&(n as u32).to_le_bytes());
        for (i, c) in &self.missing[..n] {
            out.extend_from_slice(&i.to_le_bytes());
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    pub fn decode(p: &[u8]) -> Result<Self, Bad> {
        if p.len() < 8 {
            return Err(Bad::Truncated);
        }
        let all = u32_at(p, 0) & 1 != 0;
        let n = u32_at(p, 4) as usize;
        if n > MAX_NACK || p.len() < 8 + 6 * n {
            return Err(Bad::Truncated);
        }
        let missing = (0..n)
            .map(|k| (u32_at(p, 8 + 6 * k), u16_at(p, 12 + 6 * k)))
            .collect();
        Ok(Self { all, missing })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(kind: Kind) -> Header {
        Header {
            kind,
            session: 0xDEAD_BEEF,
            seq: 7,
            window: 1 << 40,
        }
    }

    #[test]
    fn a_datagram_round_trips_and_its_crc_is_the_ieee_crc32() {
        let mut out = Vec::new();
        encode(&header(Kind::End), b"payload!", &mut out);
        assert_eq!(out.len(), HEADER + 8 + CRC);
        // CRC-32/ISO-HDLC check value of "123456789" is 0xCBF43926
        assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
        let (h, p) = decode(&out).unwrap();
        assert_eq!(h, header(Kind::End));
        assert_eq!(p, b"payload!");
    }

    #[test]
    fn bad_datagrams_are_refused_with_their_reason() {
        let mut good = Vec::new();
        encode(&header(Kind::Data), &[1, 2, 3], &mut good);
        assert_eq!(decode(&good[..HEADER]), Err(Bad::Truncated));
        assert_eq!(decode(&[]), Err(Bad::Truncated));
        assert_eq!(decode(b"GET / HTTP/1.1\r\n\r\n"), Err(Bad::Magic));
        let mut v2 = good.clone();
        v2[4] = 2;
        assert_eq!(decode(&v2), Err(Bad::Version(2)));
        for i in [5, 9, HEADER + 1, good.len() - 1] {
            let mut flipped = good.clone();
            flipped[i] ^= 0x10;
            assert_eq!(decode(&flipped), Err(Bad::Crc), "byte {i} flipped");
        }
        // a well-formed datagram of a kind this version does not know
        let mut unknown = good.clone();
        unknown.truncate(unknown.len() - CRC);
        unknown[5] = 99;
        let crc = crc32fast::hash(&unknown);
        unknown.extend_from_slice(&crc.to_le_bytes());
        assert_eq!(decode(&unknown), Err(Bad::Kind(99)));
    }

    #[test]
    fn a_frame_is_chunked_to_the_datagram_limit() {
        let len = 660 * 660 + 8;
        let n = chunk_count(len);
        assert_eq!(n, len.div_ceil(MAX_CHUNK));
        let total: usize = (0..n).map(|i| chunk_len(len, i).unwrap()).sum();
        assert_eq!(total, len);
        assert_eq!(chunk_len(len, n), None);
        let bytes = vec![7u8; chunk_len(len, n - 1).unwrap()];
        let d = Data {
            channel: 3,
            chunk: (n - 1) as u16,
            chunks: n as u16,
            index: 2,
            len: len as u32,
            tick: 99,
            bytes: &bytes,
        };
        let mut p = Vec::new();
        d.encode(&mut p);
        let mut dg = Vec::new();
        encode(&header(Kind::Data), &p, &mut dg);
        assert!(dg.len() <= MAX_DATAGRAM);
        let (_, payload) = decode(&dg).unwrap();
        assert_eq!(Data::decode(payload).unwrap(), d);
        // a chunk whose length does not fit the sample it claims is refused
        assert_eq!(Data::decode(&p[..p.len() - 1]), Err(Bad::Truncated));
        let mut lie = p.clone();
        lie[4] = 1; // chunks = 1 for a 380-chunk sample
        lie[5] = 0;
        assert_eq!(Data::decode(&lie), Err(Bad::Truncated));
        // a full data datagram is exactly the limit
        assert_eq!(HEADER + DATA_HEADER + MAX_CHUNK + CRC, MAX_DATAGRAM);
    }

    #[test]
    fn nacks_and_ends_round_trip() {
        let n = Nack {
            all: false,
            missing: vec![(0, 1), (5, 379)],
        };
        let mut p = Vec::new();
        n.encode(&mut p);
        assert_eq!(Nack::decode(&p).unwrap(), n);
        assert_eq!(Nack::decode(&p[..p.len() - 1]), Err(Bad::Truncated));
        let e = End {
            samples: 12,
            stop: true,
        };
        let mut p = Vec::new();
        e.encode(&mut p);
        assert_eq!(End::decode(&p).unwrap(), e);
    }
}
