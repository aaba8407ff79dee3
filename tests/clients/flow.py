"""The whole flow through a client no one here wrote: `openapi-python-client` generates
`recal_client` from the committed openapi/openapi.json (scripts/openapi-clients), and this
script talks to the real server through it alone — register, keys, upload a gzip CSV log and
a binary `.rlog.zst`, poll to done, page through flights with `cursor`, propose, publish,
approve by a second key, the power-up read and its 304, a bad upload's problem, audit pages —
then loads the CSV exports with pandas and checks their dtypes (issue 14 items 2 and 6).

Usage: python flow.py BASE_URL ADMIN_TOKEN GZIP_CSV_LOG RLOG_ZST_LOG
(both logs of unit SN-CLI, non-overlapping, flown before today).
"""

import datetime
import io
import sys
import time

import pandas as pd
from recal_client import AuthenticatedClient
from recal_client.api.access import create_key, get_key
from recal_client.api.compensation import (
    approve,
    audit,
    get_compensation,
    power_up,
    propose,
    publish,
    unit_audit,
)
from recal_client.api.fleet import trend
from recal_client.api.flights import get_flight, list_flights, upload
from recal_client.api.registry import create_aircraft, create_unit, get_unit, put_installation
from recal_client.models import (
    ApproveRequest,
    CompensationStatus,
    FlightStatus,
    InstallRequest,
    NewAircraftJson,
    NewKeyJson,
    NewUnitJson,
    Problem,
    ProposeRequest,
    PublishRequest,
    Role,
    SensorClassName,
)
from recal_client.types import File

SERIAL = "SN-CLI"
REG = "UR-CLI"


def check(cond, what, detail=""):
    if not cond:
        raise SystemExit(f"client flow: {what}\n{detail}")
    print(f"ok  {what}")


def main(base, admin_token, gz_log, zst_log):
    admin = AuthenticatedClient(base_url=base, token=admin_token, raise_on_unexpected_status=True)

    # Registry: an aircraft, a unit installed on it since before its flights.
    r = create_aircraft.sync_detailed(client=admin, body=NewAircraftJson(registration=REG, aircraft_type="A330-300"))
    check(r.status_code == 201 and r.headers["location"] == f"/v1/aircraft/{REG}", "aircraft created, Location set")
    r = create_unit.sync_detailed(
        client=admin,
        body=NewUnitJson(serial=SERIAL, part_number="HG-9900", sensor_class=SensorClassName.NAVIGATION),
    )
    check(r.status_code == 201 and r.parsed.serial == SERIAL, "unit created")
    since = datetime.datetime(2026, 11, 1, tzinfo=datetime.timezone.utc)
    r = put_installation.sync_detailed(
        SERIAL, client=admin, body=InstallRequest(aircraft_registration=REG, position=1, installed_at=since)
    )
    check(r.status_code == 200 and r.parsed.current.aircraft_registration == REG, "installed, dated back")

    # Keys: two maintenance people (four-eyes) and the unit's own key.
    def key(role, name, unit=None):
        body = NewKeyJson(role=role, name=name) if unit is None else NewKeyJson(role=role, name=name, unit_serial=unit)
        r = create_key.sync_detailed(client=admin, body=body)
        check(r.status_code == 201 and r.parsed.key.role == role, f"{role} key for {name}")
        got = get_key.sync(r.parsed.key.id, client=admin)
        check(got.id == r.parsed.key.id and got.name == name, f"key {name} read back by its Location")
        return AuthenticatedClient(base_url=base, token=r.parsed.token)

    ann = key(Role.MAINTENANCE, "ann")
    bob = key(Role.MAINTENANCE, "bob")
    unit = key(Role.UNIT, SERIAL, unit=SERIAL)

    # Uploads: gzip CSV and zstd binary, both as application/octet-stream (the server sniffs).
    ids = []
    for path in (gz_log, zst_log):
        with open(path, "rb") as f:
            r = upload.sync_detailed(SERIAL, client=ann, body=File(payload=f, file_name=path))
        check(r.status_code == 202 and r.parsed.status == FlightStatus.QUEUED, f"uploaded {path.rsplit('/', 1)[-1]}")
        ids.append(r.parsed.id)
    with open(gz_log, "rb") as f:
        r = upload.sync_detailed(SERIAL, client=ann, body=File(payload=f))
    check(r.status_code == 200 and r.parsed.id == ids[0], "the same log again is the same flight (200)")
    for fid in ids:
        deadline = time.monotonic() + 300
        while True:
            f = get_flight.sync(fid, client=ann)
            if f.status not in (FlightStatus.QUEUED, FlightStatus.PROCESSING) or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        check(f.status == FlightStatus.DONE and f.estimate is not None, f"flight {fid} done with an estimate")

    # A bad upload: a problem document naming the line.
    r = upload.sync_detailed(SERIAL, client=ann, body=File(payload=io.BytesIO(b"# recal-log: 1\n# unit_serial: SN-CLI\nnot,a,log\n")))
    check(r.status_code == 400 and isinstance(r.parsed, Problem), "a bad upload is 400 with a problem")
    check(r.headers["content-type"].startswith("application/problem+json"), "  as application/problem+json")
    check(isinstance(r.parsed.line, int) and r.parsed.line >= 1, f"  naming line {r.parsed.line}")

    # Flights, one per page, followed by cursor.
    seen, cursor = [], None
    while True:
        page = list_flights.sync(SERIAL, client=ann, limit=1, cursor=cursor) if cursor else list_flights.sync(SERIAL, client=ann, limit=1)
        seen += [f.id for f in page.items]
        cursor = page.next_cursor
        if not cursor:
            break
    check(sorted(seen) == sorted(ids), f"flights paged by cursor: {len(seen)}")

    # Propose from the first flight; ann publishes, the change is above the bound, bob approves.
    r = propose.sync_detailed(SERIAL, client=ann, body=ProposeRequest(from_flight_id=ids[0]))
    check(r.status_code == 201 and r.parsed.status == CompensationStatus.PROPOSED, "proposed from a flight")
    version = r.parsed.version
    check(r.headers["location"] == f"/v1/units/{SERIAL}/compensation/{version}", "  Location names the version")
    check(get_compensation.sync(SERIAL, version, client=ann).version == version, "  and reads there")
    r = publish.sync_detailed(SERIAL, version, client=ann, body=PublishRequest(work_order="WO-CLI-1"))
    check(r.status_code == 202 and r.parsed.approval is not None, "publish waits for a second person")
    r = approve.sync_detailed(SERIAL, version, client=ann, body=ApproveRequest(note="my own"))
    check(r.status_code == 403, "the requester cannot approve")
    r = approve.sync_detailed(SERIAL, version, client=bob, body=ApproveRequest(note="checked"))
    check(r.status_code == 200 and r.parsed.status == CompensationStatus.PUBLISHED, "bob approves: published")

    # Power-up: the unit's key reads its set; the ETag makes the next read a 304.
    r = power_up.sync_detailed(SERIAL, client=unit)
    check(r.status_code == 200 and r.parsed.version == version and r.parsed.signature is not None, "power-up read, signed")
    etag = r.headers["etag"]
    r = power_up.sync_detailed(SERIAL, client=unit, if_none_match=etag)
    check(r.status_code == 304 and r.headers["etag"] == etag, "If-None-Match → 304")
    r = power_up.sync_detailed(SERIAL, client=unit, if_none_match=f"W/{etag}")
    check(r.status_code == 304, "weak If-None-Match → 304")
    check(get_unit.sync(SERIAL, client=ann).compensation.version == version, "the unit shows its published set")

    # Audit pages: the unit's, then everything (admin), two entries a page.
    def pages(fetch):
        actions, cursor = [], None
        while True:
            page = fetch(cursor)
            actions += [e.action for e in page.items]
            cursor = page.next_cursor
            if not cursor:
                return actions

    acts = pages(lambda c: unit_audit.sync(SERIAL, client=ann, limit=2, **({"cursor": c} if c else {})))
    check({"propose", "request-approval", "approve", "publish"} <= set(acts), f"unit audit: {[str(a) for a in acts]}")
    acts = pages(lambda c: audit.sync(client=admin, limit=2, **({"cursor": c} if c else {})))
    made = acts.count("key-create")
    check(made >= 3 and {"propose", "approve", "publish"} <= set(acts), f"the whole audit trail: {made} key-create among {len(acts)}")

    # CSV exports through the same client's HTTP session, loaded by pandas.
    http = ann.get_httpx_client()
    csv = lambda path: pd.read_csv(io.StringIO(http.get(path, headers={"accept": "text/csv"}).text))
    t = csv(f"/v1/units/{SERIAL}/trend")
    check(len(t) == 2, "trend CSV: one row per flight")
    for col in ("operating_hours", "gyro_x_deg_h", "gyro_x_sigma_deg_h", "gyro_x_limit_deg_h", "accel_x_ug", "accel_z_smoothed_ug", "accel_x_limit_ug"):
        check(t[col].dtype == "float64", f"  {col} is float64")
    check(t["suspect"].dtype == "bool", "  suspect is bool")
    check(t["gyro_x_forecast_status"].dtype == "object", "  forecast status is text")
    check(pd.to_datetime(t["started_at"], utc=True).notna().all(), "  started_at parses as times")
    check((t["gyro_x_limit_deg_h"] == 0.03).all(), "  the navigation limit on every row")
    t = csv("/v1/fleet/trends")
    check(len(t) > 0 and t["unit_count"].dtype == "int64" and (t["unit_count"] == 1).all(), "fleet CSV: unit_count is an int64 count", t)
    check(t["bias_abs_median"].dtype == "float64" and set(t["value_unit"]) == {"deg_h", "ug"}, "  values float64, value_unit names the unit")
    f = csv(f"/v1/units/{SERIAL}/flights")
    for col in ("estimate.gyro_drift_x_deg_h", "estimate.accel_bias_z_ug", "estimate.final_position_error_north_m", "duration_s"):
        check(f[col].dtype == "float64", f"flights CSV: {col} is float64")
    check(f["sample_count"].dtype == "int64", "  sample_count is int64")
    print("client flow: every step passed")


if __name__ == "__main__":
    main(*sys.argv[1:5])
