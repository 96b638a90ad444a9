"""Build ``occjax/calibrate/data/devices.json`` (package data) from its source of truth,
``calibration/devices.json`` (the published base figures per device, with their sources), with
:func:`occjax.calibrate.devices.build_database`; re-run after editing the source:

    python scripts/calibration_devices_build.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from occjax.calibrate.devices import DEFAULT_DB, build_database  # noqa: E402

SOURCE = ROOT / "calibration" / "devices.json"


def main():
    db = build_database(json.loads(SOURCE.read_text()))
    DEFAULT_DB.write_text(json.dumps(db, indent=1) + "\n")
    print(f"wrote {DEFAULT_DB} ({len(db['devices'])} devices) from {SOURCE}")


if __name__ == "__main__":
    main()
