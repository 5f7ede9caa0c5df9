"""Summarize a schemathesis NDJSON report against the served OpenAPI document.

Usage: python3 summarize.py REPORT_DIR OPENAPI_JSON

Schemathesis prints one failure per operation and kind; this lists every (operation, status,
content type) the run saw, with the problem `code` for errors, and marks the answers the
document does not describe (undocumented status or content type) and every 5xx, so one run
shows all of them, not only the first of each kind.
"""

from __future__ import annotations

import base64
import collections
import glob
import json
import re
import sys


def templates(doc: dict) -> list[tuple[str, re.Pattern, str, dict]]:
    out = []
    for path, item in doc["paths"].items():
        rx = re.compile("^" + re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(path)) + "$")
        for method, op in item.items():
            if isinstance(op, dict) and "responses" in op:
                out.append((method.upper(), rx, path, op["responses"]))
    # Literal paths before templated ones (/v1/models/calibrate before /v1/models/{id}).
    out.sort(key=lambda t: t[2].count("{"))
    return out


def main() -> int:
    report_dir, openapi = sys.argv[1], sys.argv[2]
    doc = json.load(open(openapi))
    ops = templates(doc)
    seen: collections.Counter = collections.Counter()
    for path in glob.glob(report_dir + "/*.ndjson"):
        for line in open(path):
            try:
                event = json.loads(line)
            except ValueError:
                continue  # a line cut short (e.g. the disk filled up while schemathesis wrote it)
            for value in event.values():
                interactions = ((value.get("recorder") or {}).get("interactions")) or {}
                for it in interactions.values():
                    req, resp = it.get("request") or {}, it.get("response")
                    if not resp:
                        continue
                    method = req.get("method", "")
                    url_path = "/" + req.get("uri", "").split("://", 1)[-1].split("/", 1)[-1].split("?")[0]
                    match = next((t for t in ops if t[0] == method and t[1].match(url_path)), None)
                    if match is None:
                        continue  # methods the operation does not have (405 probes)
                    status = resp.get("status_code")
                    ctype = (resp.get("headers", {}).get("content-type") or [""])[0].split(";")[0]
                    code = ""
                    if status and status >= 400:
                        content = resp.get("content")
                        if isinstance(content, dict) and "$base64" in content:
                            content = base64.b64decode(content["$base64"]).decode("utf-8", "replace")
                        try:
                            code = json.loads(content or "").get("code", "")
                        except (ValueError, AttributeError):
                            code = (content or "")[:50]
                    documented = match[3].get(str(status)) or match[3].get(f"{str(status)[0]}XX")
                    notes = []
                    if status and status >= 500:
                        notes.append("SERVER ERROR")
                    if documented is None:
                        notes.append("undocumented status")
                    elif ctype and documented.get("content") and ctype not in documented["content"]:
                        notes.append("undocumented content type")
                    seen[(f"{method} {match[2]}", status, ctype, code, ", ".join(notes))] += 1
    flagged = 0
    for (op, status, ctype, code, notes), n in sorted(seen.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0)):
        mark = "!!" if notes else "  "
        flagged += bool(notes)
        print(f"{mark} {n:5d}  {op:40s} {status} {ctype:28s} {code:24s} {notes}")
    print(f"{flagged} kinds of answer not described by the document (marked !!)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
