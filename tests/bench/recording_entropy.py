#!/usr/bin/env python3
"""Where a recording's bytes are (issue 21, docs/benchmarks.md "What compresses"): for an MCAP
file of mrac-recorder, zstd (level 3, the recorder's) of its messages in file order, per
channel, and per field of the sample blocks (each field's values of the whole run as one
column); and what the DAQ's native form would give: y as 16-bit ADC counts, u as 16-bit DAC
counts (the twin's default calibration: +-10 V, 16 bits, amplifier gain 20, sensor 1 V/um).
Numbers, not a test.
    /usr/bin/python3 tests/bench/recording_entropy.py FILE.mcap [BUILD_DIR]
Needs numpy and the zstd program; `mrac record recover` makes the uncompressed copy it reads
and `mrac record export` the sample blocks' CSV."""
import collections
import csv
import os
import struct
import subprocess
import sys
import tempfile

import numpy as np


def records(buf, off, end):
    while off + 9 <= end:
        op = buf[off]
        ln = struct.unpack_from("<Q", buf, off + 1)[0]
        yield op, off + 9, ln
        off += 9 + ln


def messages(path):
    """(channel id, data) of every message of an MCAP file with uncompressed chunks."""
    buf = open(path, "rb").read()
    out = []
    for op, b, _ in records(buf, 8, len(buf) - 8):
        if op != 0x06:  # chunk
            continue
        p = b + 28  # message_start_time, message_end_time, uncompressed_size, uncompressed_crc
        cl = struct.unpack_from("<I", buf, p)[0]
        if buf[p + 4:p + 4 + cl]:
            sys.exit("recording_entropy.py: expected uncompressed chunks")
        p += 4 + cl
        rl = struct.unpack_from("<Q", buf, p)[0]
        p += 8
        for op2, b2, ln2 in records(buf, p, p + rl):
            if op2 == 0x05:  # message: channel u16, sequence u32, log_time u64, publish_time u64, data
                out.append((struct.unpack_from("<H", buf, b2)[0], buf[b2 + 22:b2 + ln2]))
    return out


def zstd_size(data, work):
    p = os.path.join(work, "z")
    with open(p, "wb") as f:
        f.write(data)
    subprocess.run(["zstd", "-q", "-3", "-f", p, "-o", p + ".zst"], check=True)
    return os.path.getsize(p + ".zst")


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    src = sys.argv[1]
    mrac = os.path.join(sys.argv[2] if len(sys.argv) > 2 else "build", "bin", "mrac")
    work = tempfile.mkdtemp(prefix="nanomrac-entropy.")
    plain = os.path.join(work, "plain.mcap")
    subprocess.run([mrac, "record", "recover", src, "--compression", "none", "-o", plain], check=True,
                   stdout=subprocess.DEVNULL)
    msgs = messages(plain)
    all_bytes = b"".join(d for _, d in msgs)
    z = zstd_size(all_bytes, work)
    print(f"{len(msgs)} messages, {len(all_bytes)} bytes -> zstd-3 {z} (ratio {len(all_bytes) / z:.2f})")
    by = collections.defaultdict(list)
    for ch, d in msgs:
        by[ch].append(d)
    for ch, ds in sorted(by.items()):
        data = b"".join(ds)
        zz = zstd_size(data, work)
        print(f"  channel {ch:2}: {len(ds):6} messages {len(data):10} bytes -> {zz:9} ({len(data) / zz:.2f})")
    samples_csv = os.path.join(work, "samples.csv")
    subprocess.run([mrac, "record", "export", src, "--topic", "nanomrac/samples", "--csv", "-o", samples_csv],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rows = list(csv.DictReader(open(samples_csv)))
    n = len(rows)
    cols = {c: np.array([float(r[c]) for r in rows]) for c in ("r", "y_m", "y", "u", "flags")}
    print(f"sample fields, {n} samples, each field of the run as one column:")
    total = 0
    for c, dt in (("r", "<f8"), ("y_m", "<f8"), ("y", "<f8"), ("u", "<f8"), ("flags", "<u4")):
        raw = cols[c].astype(dt).tobytes()
        zz = zstd_size(raw, work)
        total += zz
        print(f"  {c:6} {len(raw):9} bytes -> {zz:8} ({len(raw) / zz:6.2f}), {zz / n:.2f} bytes per sample")
    lsb = 20.0 / 65536
    y_counts = np.round(cols["y"] / lsb)
    exact = bool(np.all(y_counts * lsb == cols["y"]))
    zy = zstd_size(y_counts.astype("<i2").tobytes(), work)
    u_counts = np.round(np.clip(cols["u"] / 20.0, -10.0, 10.0 - lsb) / lsb)
    zu = zstd_size(u_counts.astype("<i2").tobytes(), work)
    print(f"  y as ADC counts (int16; y on the ADC grid exactly: {exact}): {zy / n:.2f} bytes per sample")
    print(f"  u as DAC counts (int16): {zu / n:.2f} bytes per sample")
    zr, zym, zyd, zud = (zstd_size(cols[c].astype("<f8").tobytes(), work) for c in ("r", "y_m", "y", "u"))
    print(f"  the block's fields as doubles: {total / n:.2f} bytes per sample; with y and u as counts: "
          f"{(total - zyd - zud + zy + zu) / n:.2f}")


if __name__ == "__main__":
    main()
