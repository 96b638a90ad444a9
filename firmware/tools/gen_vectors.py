"""Generate a C header from the shared line-code vectors (tests/vectors/line_code.json).

Usage: python3 gen_vectors.py IN.json OUT.h. Run by the Makefile whenever the JSON changes, so the
host-tier unit tests always compare the C packet builder with the current vectors.
"""

import json
import sys


def main(src: str, dst: str) -> None:
    with open(src) as f:
        vec = json.load(f)
    if vec.get("format") != "occjax-line-code-vectors/1":
        raise SystemExit(f"{src}: unexpected format {vec.get('format')!r}")
    lines = ["/* generated from tests/vectors/line_code.json by tools/gen_vectors.py: do not edit */"]
    lines.append(f"#define VEC_ID_BITS {int(vec['id_bits'])}")
    for name, fr in vec["framings"].items():
        packets = fr["packets"]
        n = len(packets)
        lines.append(f"#define VEC_{name.upper()}_COUNT {n}")
        lines.append(f"#define VEC_{name.upper()}_LENGTH {int(fr['packet_length'])}")
        lines.append(f"static const char *const VEC_{name.upper()}[{n}] = {{")
        for i in range(n):
            s = packets[str(i)]
            if set(s) - {"0", "1"} or len(s) != fr["packet_length"]:
                raise SystemExit(f"{src}: framings.{name}.packets.{i}: bad packet {s!r}")
            lines.append(f'    "{s}",')
        lines.append("};")
    with open(dst, "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
