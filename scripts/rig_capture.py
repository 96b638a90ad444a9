"""Capture a recording from a camera while the rig runs (see occjax.rig.capture).

    python scripts/rig_capture.py --port /dev/ttyUSB0 --boot-wait 2 --camera 0 --frames 300 \
        --exposure -11 --exposure-s 1e-4 --fps 30 --out runs/rec1 \
        --led 0:0,0,2.6 --led 1:1.2,0,2.6 --led 2:0,1.2,2.6 --led 3:1.2,1.2,2.6

Each --led places one rig channel's LED (world metres, recording convention). The recording's line
code and LED IDs are read from the rig; rig_log.jsonl in the recording says what ran when.
Same as ``occjax rig --port P capture ...``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's occjax

from occjax.cli import main  # noqa: E402

if __name__ == "__main__":
    argv = sys.argv[1:]
    if "--port" not in argv:
        raise SystemExit(
            "usage: rig_capture.py --port PORT [--boot-wait S] --camera SRC --frames N --out DIR --led ..."
        )
    i = argv.index("--port")
    head = ["rig", *argv[i : i + 2]]
    rest = argv[:i] + argv[i + 2 :]
    if "--boot-wait" in rest:
        j = rest.index("--boot-wait")
        head += rest[j : j + 2]
        rest = rest[:j] + rest[j + 2 :]
    sys.exit(main(head + ["capture", *rest]))
