"""Decodes every message of a DART log with the reference ROS 2 decoder and compares
it with `dart log export --csv`.

    python3 tests/ros2_decode.py LOG CSV_DIR

The decoder is `mcap-ros2-support` (the Python `mcap` reader with its ROS 2
`DecoderFactory`): it parses each channel's `ros2msg` schema and reads the CDR payload
itself, independently of DART's Rust codec. For every channel, the decoded messages,
flattened to DART's dotted leaf names (`p_fixed.x`, `markers.3.id`; fixed arrays by
index; `uint8[N]` buffers as one hex leaf), must equal the rows of `CSV_DIR/TOPIC.csv`
one for one: floats bit for bit (NaN equal to NaN), integers and booleans exactly.

Prints one summary line and exits 0 when everything matched, 1 with the first
difference otherwise, 2 when a channel cannot be decoded at all.
Run by tests/ros2_decoder.rs; the packages are installed by `cargo xtask setup`.
"""

import array
import csv
import math
import os
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def flatten(value, path, out):
    """DART's leaf order and names: struct fields in order, arrays by index."""
    if isinstance(value, (bytes, bytearray)):
        out.append((path, bytes(value)))
    elif isinstance(value, (list, tuple, array.array)):
        for i, v in enumerate(value):
            flatten(v, f"{path}.{i}" if path else str(i), out)
    elif hasattr(value, "__slots__") and not isinstance(value, (bool, int, float, str)):
        for name in value.__slots__:
            flatten(getattr(value, name), f"{path}.{name}" if path else name, out)
    else:
        out.append((path, value))


def same(decoded, cell):
    if isinstance(decoded, bytes):
        return decoded.hex() == cell
    if isinstance(decoded, bool):
        return cell == ("1" if decoded else "0")
    if isinstance(decoded, int):
        return int(cell) == decoded
    if isinstance(decoded, float):
        x = float(cell)
        if math.isnan(decoded):
            return math.isnan(x)
        return struct.pack("<d", x) == struct.pack("<d", decoded)
    return False


def main():
    csv.field_size_limit(1 << 30)  # camera frames: 871,200 hex digits in one cell
    log, csv_dir = sys.argv[1], sys.argv[2]
    rows = {}  # topic -> (header, iterator over rows, count)
    checked = 0
    channels = set()
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            topic = channel.topic
            if topic not in rows:
                path = os.path.join(csv_dir, topic + ".csv")
                fh = open(path, newline="")
                r = csv.reader(fh)
                header = next(r)
                rows[topic] = [header, r, 0, schema.name]
            header, r, n, _ = rows[topic]
            row = next(r, None)
            where = f"{topic} message {n} (log time {message.log_time} ns)"
            if row is None:
                print(f"{where}: the CSV export has fewer rows than the log has messages")
                return 1
            leaves = []
            flatten(decoded, "", leaves)
            port = header[2].split(".")[0] if len(header) > 2 else ""
            names = [f"{port}.{p}" for p, _ in leaves]
            if names != header[2:]:
                print(f"{where}: decoded fields {names[:6]}... differ from the CSV columns {header[2:8]}...")
                return 1
            for (name, value), cell in zip(leaves, row[2:]):
                if not same(value, cell):
                    print(f"{where}: {port}.{name}: decoder {value!r}, dart log export {cell!r}")
                    return 1
            rows[topic][2] = n + 1
            checked += 1
            channels.add(topic)
    for topic, (header, r, n, _) in rows.items():
        if next(r, None) is not None:
            print(f"{topic}: the CSV export has more rows than the log's {n} messages")
            return 1
    exported = {f[:-4] for f in os.listdir(csv_dir) if f.endswith(".csv")}
    silent = {t for t in exported if t not in rows}
    for t in silent:
        with open(os.path.join(csv_dir, t + ".csv"), newline="") as fh:
            if len(list(csv.reader(fh))) > 1:
                print(f"{t}: exported rows but the decoder saw no message")
                return 1
    types = sorted({v[3] for v in rows.values()})
    print(f"decoded {checked} messages on {len(channels)} channels ({len(types)} types: "
          f"{', '.join(types)}) with mcap-ros2-support: all equal to dart log export")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Exception as e:  # a schema the decoder refuses, a payload it cannot read
        print(f"the ROS 2 decoder failed: {type(e).__name__}: {e}")
        sys.exit(2)
