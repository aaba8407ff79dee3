// A typed client a unit's start-up code could be: the types come from `openapi-typescript`
// (recal.d.ts, generated from openapi/openapi.json by scripts/openapi-clients); `tsc --noEmit`
// checks that the power-up read and an upload type-check against the committed document.
import type { components, paths } from "./recal";

type CompensationSet = components["schemas"]["CompensationJson"];
type Flight = components["schemas"]["FlightJson"];
type PowerUp = paths["/v1/units/{serial}/compensation"]["get"];
type Upload = paths["/v1/units/{serial}/flights"]["post"];

/** The latest published set, or `null` when the set held (its ETag) is still current. */
export async function powerUp(
  base: string,
  token: string,
  serial: PowerUp["parameters"]["path"]["serial"],
  held?: { etag: string; set: CompensationSet },
): Promise<{ etag: string; set: CompensationSet } | null> {
  const headers: Record<string, string> = { authorization: `Bearer ${token}` };
  const ifNoneMatch: PowerUp["parameters"]["header"] = { "If-None-Match": held?.etag };
  if (ifNoneMatch?.["If-None-Match"]) headers["if-none-match"] = ifNoneMatch["If-None-Match"];
  const r = await fetch(`${base}/v1/units/${encodeURIComponent(serial)}/compensation`, { headers });
  if (r.status === 304) return null;
  if (r.status !== 200) {
    const p: components["schemas"]["Problem"] = await r.json();
    throw new Error(`${p.type}: ${p.detail}`);
  }
  const set: PowerUp["responses"][200]["content"]["application/json"] = await r.json();
  const gyro: number = set.gyro_drift_deg_h.x + set.gyro_drift_deg_h.y + set.gyro_drift_deg_h.z;
  const status: "proposed" | "published" | "retired" | "superseded" | "revoked" = set.status;
  void gyro;
  void status;
  return { etag: r.headers.get("etag") ?? "", set };
}

/** Uploads a log's bytes (any form: the server sniffs CSV, `.rlog`, gzip, zstd). */
export async function upload(
  base: string,
  token: string,
  serial: Upload["parameters"]["path"]["serial"],
  log: ArrayBuffer,
): Promise<Flight> {
  const r = await fetch(`${base}/v1/units/${encodeURIComponent(serial)}/flights`, {
    method: "POST",
    headers: { authorization: `Bearer ${token}`, "content-type": "application/octet-stream" },
    body: log,
  });
  if (r.status === 202 || r.status === 200) {
    const f: Upload["responses"][202]["content"]["application/json"] = await r.json();
    const queued: boolean = f.status === "queued";
    void queued;
    return f;
  }
  const p: components["schemas"]["Problem"] = await r.json();
  throw new Error(`${p.type} at line ${p.line ?? "?"}: ${p.detail}`);
}
