#!/usr/bin/env python3
"""Writes the bad-input corpus, tests/data/bad/: one file per case and cases.tsv, the table of
each file's expected answer (status, problem type, and for an accepted log the flight's final
status and problem type). Deterministic (seeded). Needs the `zstd` command.
tests/api/bad_input.rs uploads every file to a fresh server and checks the table."""
import gzip, math, pathlib, random, struct, subprocess

OUT = pathlib.Path(__file__).resolve().parent.parent / "tests/data/bad"
SERIAL = "SN-BAD"
RATE = 10.0
OMEGA = 7.292115e-5
LAT = 50.345
G = 9.8105
COLS = ["t_s", "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s",
        "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2", "baro_alt_m"]

def header(**over):
    keys = {"recal-log": "1", "unit_serial": SERIAL, "started_at": "2026-09-01T06:00:00Z",
            "sample_rate_hz": f"{RATE:g}", "initial_lat_deg": f"{LAT}", "initial_lon_deg": "30.895",
            "earth_model": "wgs84"}
    keys.update(over)
    return "".join(f"# {k}: {v}\n" for k, v in keys.items() if v is not None)

def sample(t, moving):
    """Body X north, Y up, Z east at rest; while moving, a slow manoeuvre on every axis."""
    wx, wy, wz = OMEGA * math.cos(math.radians(LAT)), OMEGA * math.sin(math.radians(LAT)), 0.0
    fx, fy, fz = 0.0, G, 0.0
    if moving:
        wx += 0.02 * math.sin(0.05 * t); wy += 0.03 * math.sin(0.07 * t); wz += 0.01 * math.cos(0.04 * t)
        fx += 0.8 * math.sin(0.03 * t); fz += 0.3 * math.cos(0.05 * t)
    return [wx, wy, wz, fx, fy, fz, 130.0]

def rows(n, moving=lambda t: False, t0=0.0):
    return [[t0 + k / RATE] + sample(t0 + k / RATE, moving(t0 + k / RATE)) for k in range(n)]

def csv(hdr, body, cols=COLS):
    lines = [hdr, ",".join(cols) + "\n"]
    lines += [",".join(repr(v) if isinstance(v, float) else str(v) for v in r) + "\n" for r in body]
    return "".join(lines).encode()

def zst(b):
    return subprocess.run(["zstd", "-19", "-q", "-c"], input=b, capture_output=True, check=True).stdout

def gz(b):
    return gzip.compress(b, mtime=0)

def rlog(hdr, body, cols=COLS):
    text = (hdr + ",".join(cols) + "\n").encode()
    out = b"\x89RLOG\r\n\x1a" + struct.pack("<I", len(text)) + text
    for r in body:
        out += struct.pack(f"<{len(r)}d", *r)
    return out

rnd = random.Random(20261213)
short = rows(50)
cases = []

def case(name, data, ctype, status, ptype, final="", final_type="", note=""):
    (OUT / name).write_bytes(data)
    cases.append((name, ctype, str(status), ptype, final, final_type, note))

CSV, GZ, ZST, BIN = "text/csv", "application/gzip", "application/zstd", "application/octet-stream"
ok = csv(header(), short)
case("empty.csv", b"", CSV, 400, "log-empty", note="no bytes at all")
case("binary-junk.bin", bytes(rnd.getrandbits(8) for _ in range(4096)), BIN, 400, "log-not-a-log", note="random bytes")
case("not-a-log.csv", b"hello,world\n1,2\n", CSV, 400, "log-not-a-log", note="first line is not # recal-log")
case("header-only.csv", csv(header(), []), CSV, 400, "log-no-samples", note="header and column row, no samples")
case("header-only-no-columns.csv", header().encode(), CSV, 400, "log-columns", note="header lines only")
case("wrong-version.csv", csv(header(**{"recal-log": "2"}), short), CSV, 400, "log-version", note="recal-log: 2")
case("missing-started-at.csv", csv(header(started_at=None), short), CSV, 400, "log-header", note="required key missing")
case("missing-sample-rate.csv", csv(header(sample_rate_hz=None), short), CSV, 400, "log-header", note="required key missing")
dup = header() + f"# unit_serial: {SERIAL}\n"
case("duplicated-key.csv", csv(dup, short), CSV, 400, "log-header", note="unit_serial twice")
case("bad-started-at.csv", csv(header(started_at="yesterday"), short), CSV, 400, "log-header", note="not RFC 3339")
case("latitude-out-of-range.csv", csv(header(initial_lat_deg="95"), short), CSV, 400, "log-header", note="initial_lat_deg 95")
case("rate-zero.csv", csv(header(sample_rate_hz="0"), short), CSV, 400, "log-header", note="sample_rate_hz 0")
case("unknown-earth-model.csv", csv(header(earth_model="flat"), short), CSV, 400, "log-header", note="earth_model flat")
case("bad-serial-characters.csv", csv(header(unit_serial="SN BAD;"), short), CSV, 400, "log-header", note="serial with a space and ;")
case("wrong-unit-serial.csv", csv(header(unit_serial="SN-OTHER"), short), CSV, 400, "unit-mismatch", note="the log is another unit's")
many = header() + "".join(f"# extra_{k}: x\n" for k in range(1100))
case("too-many-header-lines.csv", csv(many, short), CSV, 400, "log-header", note="1100 unknown keys (cap 1024 lines)")
case("missing-column.csv", csv(header(), [r[:-1] for r in short], COLS[:-1]), CSV, 400, "log-columns", note="no baro_alt_m")
case("extra-column.csv", csv(header(), [r + [20.0] for r in short], COLS + ["temp_c"]), CSV, 400, "log-columns", note="unknown column temp_c")
case("duplicated-column.csv", csv(header(), [r + [1.0] for r in short], COLS + ["accel_x_m_s2"]), CSV, 400, "log-columns", note="accel_x_m_s2 twice")
case("increment-columns-as-rate.csv", csv(header(), short, ["t_s", "dtheta_x_rad", "dtheta_y_rad", "dtheta_z_rad", "dv_x_m_s", "dv_y_m_s", "dv_z_m_s", "baro_alt_m"]), CSV, 400, "log-columns", note="increment columns without sample_kind: increment")
bad = [r[:] for r in short]; bad[20] = bad[20][:-2]
case("row-too-few-fields.csv", csv(header(), bad), CSV, 400, "log-value", note="row 21 has 6 values")
bad = [r[:] for r in short]; bad[20] = bad[20] + [1.0]
case("row-too-many-fields.csv", csv(header(), bad), CSV, 400, "log-value", note="row 21 has 9 values")
for name, v in [("nan-value.csv", "NaN"), ("inf-value.csv", "inf"), ("minus-inf-value.csv", "-inf"), ("not-a-number.csv", "abc"), ("empty-value.csv", "")]:
    bad = [r[:] for r in short]; bad[30][4] = v
    case(name, csv(header(), bad), CSV, 400, "log-value", note=f"accel_x `{v}` on row 31")
bad = [r[:] for r in short]; bad[11][0] = bad[9][0]
case("time-backwards.csv", csv(header(), bad), CSV, 400, "log-time", note="row 12 is earlier than row 11")
bad = [r[:] for r in short]; bad[10][0], bad[11][0] = bad[11][0], bad[10][0]
case("rows-swapped.csv", csv(header(), bad), CSV, 400, "log-time", note="rows 11 and 12 swapped (seen as a gap)")
bad = [r[:] for r in short]; bad[11][0] = bad[10][0]
case("time-repeated.csv", csv(header(), bad), CSV, 400, "log-time", note="the same t twice")
bad = short[:20] + short[36:]
case("gap.csv", csv(header(), bad), CSV, 400, "log-time", note="16 samples (1.6 s) missing: longer than the 1 s bridged")
bad = short[:2] + short[4:]
case("gap-at-start.csv", csv(header(), bad), CSV, 400, "log-time", note="a gap 2 samples after the start: too few neighbours to bridge it")
case("wrong-rate.csv", csv(header(sample_rate_hz="100"), short), CSV, 400, "log-time", note="header says 100 Hz, samples are 10 Hz")
bad = [r[:] for r in short]; bad[5][0] += 3e-3
case("time-off-grid.csv", csv(header(), bad), CSV, 400, "log-time", note="t 3 ms off the grid (jitter tolerance: 1 % of the period)")
case("line-10mb.csv.gz", gz(header().encode() + b"t_s," + b"x" * (10 << 20) + b"\n"), GZ, 400, "log-line-too-long", note="a 10 MB column row (cap 64 KiB)")
good_gz = gz(ok)
case("truncated.csv.gz", good_gz[: len(good_gz) // 2], GZ, 400, "log-compression", note="gzip cut in half")
good_zst = zst(ok)
case("truncated.csv.zst", good_zst[: len(good_zst) // 2], ZST, 400, "log-compression", note="zstd cut in half")
case("gzip-magic-then-junk.gz", b"\x1f\x8b\x08\x00" + bytes(rnd.getrandbits(8) for _ in range(2000)), GZ, 400, "log-compression", note="gzip magic, junk after")
case("zstd-magic-then-junk.zst", b"\x28\xb5\x2f\xfd" + bytes(rnd.getrandbits(8) for _ in range(2000)), ZST, 400, "log-compression", note="zstd magic, junk after")
case("bomb.csv.zst", zst(csv(header(), rows(150_000))), ZST, 413, "payload-too-large", note="a valid log decoding past the 4 MiB test cap")
case("compressed-json.json.gz", gz(b'{"not": "a log"}'), GZ, 400, "log-not-a-log", note="gzip of something else")
case("binary-truncated-record.rlog", rlog(header(), short)[:-5], BIN, 400, "log-truncated", note="last record cut short")
case("binary-bad-magic.rlog", b"\x89RLOG\n\x1a\x00" + rlog(header(), short)[8:], BIN, 400, "log-not-a-log", note="magic mangled by a text-mode transfer")
case("binary-header-length-huge.rlog", b"\x89RLOG\r\n\x1a" + struct.pack("<I", 0xFFFFFFFF) + b"# recal-log: 1\n", BIN, 400, "log-header", note="header block length 4 GiB")
bad = [r[:] for r in short]; bad[7][2] = float("nan")
case("binary-nan.rlog", rlog(header(), bad), BIN, 400, "log-value", note="NaN in record 7")
# Logs that parse but that the method cannot use: accepted (202), the flight ends rejected.
case("no-final-rest.csv.gz", gz(csv(header(), rows(6000, lambda t: t >= 300.0))), GZ, 202, "", "rejected", "no-final-rest-window", note="still 300 s, then moving to the end")
case("short-initial-rest.csv.gz", gz(csv(header(started_at="2026-09-02T06:00:00Z"), rows(6000, lambda t: 30.0 <= t < 300.0))), GZ, 202, "", "rejected", "no-initial-rest-window", note="still 30 s only at the start")
zeroed = rows(6000, lambda t: 200.0 <= t < 400.0)
for r in zeroed[3000:3005]:
    r[1:7] = [0.0] * 6
case("zero-filled.csv.gz", gz(csv(header(started_at="2026-09-04T06:00:00Z"), zeroed)), GZ, 202, "", "rejected", "zero-filled-samples", note="0.5 s in flight read zero on all six IMU channels (a recorder's filled dropout)")
case("never-moves.csv.gz", gz(csv(header(started_at="2026-09-03T06:00:00Z"), rows(6000))), GZ, 202, "", "rejected", "never-moves", note="parked for 600 s, never flies")

with open(OUT / "cases.tsv", "w") as f:
    f.write("# file\tcontent_type\tstatus\tproblem_type\tflight_status\tflight_problem_type\twhat\n")
    for c in cases:
        f.write("\t".join(c) + "\n")
print(f"{len(cases)} cases in {OUT}")
