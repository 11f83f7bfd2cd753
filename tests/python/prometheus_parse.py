"""Fetches a Prometheus text exposition over HTTP and parses it with the official
`prometheus_client` parser. Prints {family: {"type", "samples": [{"name", "labels", "value"}]}}.
Exits non-zero if the text does not parse.

Usage: prometheus_parse.py URL"""

import json
import sys
import urllib.request

from prometheus_client.parser import text_string_to_metric_families


def main(url):
    with urllib.request.urlopen(url, timeout=10) as r:
        ctype = r.headers.get("Content-Type", "")
        text = r.read().decode()
    families = {}
    for f in text_string_to_metric_families(text):
        families[f.name] = {
            "type": f.type,
            "samples": [{"name": s.name, "labels": s.labels, "value": s.value} for s in f.samples],
        }
    print(json.dumps({"content_type": ctype, "families": families}))


if __name__ == "__main__":
    main(sys.argv[1])
