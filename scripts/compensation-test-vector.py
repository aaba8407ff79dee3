#!/usr/bin/env python3
"""Writes tests/data/compensation_test_vector.json: a compensation set laid out as
docs/compensation-signing.md says, signed with a fixed Ed25519 seed — built here,
independently of the Rust code, which tests/signing.rs checks against it.
Needs the `cryptography` package."""
import hashlib, json, struct, pathlib
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from cryptography.hazmat.primitives import serialization

seed = bytes(range(1, 33))
key = Ed25519PrivateKey.from_private_bytes(seed)
pub = key.public_key().public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
key_id = hashlib.sha256(pub).hexdigest()[:16]
fields = {
    "unit_serial": "SN-000123",
    "version": 42,
    "issued_at_unix_s": 1796000000,
    "expires_at_unix_s": 1796000000 + 30 * 86400,
    "gyro_deg_h": [0.0123, -0.0071, 0.0049],
    "accel_ug": [-31.5, 0.0, 48.25],
    "key_id": key_id,
}
serial = fields["unit_serial"].encode()
b = b"RCALCOMP" + struct.pack("<H", 1) + struct.pack("<H", len(serial)) + serial
b += struct.pack("<Q", fields["version"])
b += struct.pack("<q", fields["issued_at_unix_s"]) + struct.pack("<q", fields["expires_at_unix_s"])
b += struct.pack("<6d", *fields["gyro_deg_h"], *fields["accel_ug"])
b += struct.pack("<B", len(key_id)) + key_id.encode()
vector = {
    "about": "docs/compensation-signing.md layout v1, Ed25519 (RFC 8032); made by scripts/compensation-test-vector.py",
    "seed_hex": seed.hex(),
    "public_key_hex": pub.hex(),
    "fields": fields,
    "layout_hex": b.hex(),
    "signature_hex": key.sign(b).hex(),
}
out = pathlib.Path(__file__).resolve().parent.parent / "tests/data/compensation_test_vector.json"
out.write_text(json.dumps(vector, indent=2) + "\n")
print(out)
