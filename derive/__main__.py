"""``python -m derive``: prove every claim, then generate the code into ``generated/``.

Exits non-zero if any proof fails (and then generates nothing).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from derive import codegen, proofs, report

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m derive", description=__doc__)
    parser.add_argument("--out", type=Path, default=ROOT / "generated",
                        help="output folder (default: generated/)")
    parser.add_argument("--skip-proofs", action="store_true",
                        help="generate code without re-running the proofs (the report is kept)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.skip_proofs:
        claims, seconds = [], {}
        for i, make in enumerate(proofs.ALL_CLAIMS, start=1):
            t = time.perf_counter()
            claim = make()
            seconds[claim.name] = time.perf_counter() - t
            claims.append(claim)
            mark = "proved" if claim.proved else "FAILED"
            print(f"[{i:2d}/{len(proofs.ALL_CLAIMS)}] {mark:6s} {claim.name} "
                  f"({claim.equation}) {seconds[claim.name]:.1f}s", flush=True)
        (args.out / "derivation_report.md").write_text(report.render(claims))
        failed = [c.name for c in claims if not c.proved]
        if failed:
            print(f"derive: {len(failed)} claim(s) NOT proved: {', '.join(failed)}", file=sys.stderr)
            return 1
        print(f"derive: all {len(claims)} claims proved; report in "
              f"{args.out / 'derivation_report.md'}")
    t = time.perf_counter()
    codegen.generate(args.out)
    print(f"derive: code generated in {time.perf_counter() - t:.1f}s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
