"""``python -m derive``: prove every claim, then generate the code into ``generated/``.

Exits non-zero if any proof fails (and then generates nothing).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from derive import codegen, family, proofs, report

ROOT = Path(__file__).resolve().parents[1]


def derive_member(name: str, out: Path) -> bool:
    """Prove the family's claims for member ``name`` and generate ``out/<name>/`` (issue 21);
    then re-render the claim x model table of ``out/derivation_report.md`` from the members'
    manifests. False if a claim is refuted (and then nothing is generated for it)."""
    import json

    from derive import family_codegen, family_proofs, family_quadrature

    mb = family.member(name)
    t = time.perf_counter()
    claims = family_proofs.run(mb)
    for c in claims:
        print(f"  {name}: {'proved' if c.proved else 'REFUTED':7s} {c.name} ({c.equation})", flush=True)
    failed = [c.name for c in claims if not c.proved]
    if failed:
        print(f"derive: {name}: {len(failed)} claim(s) refuted: {', '.join(failed)}", file=sys.stderr)
        return False
    quadrature = family_quadrature.study(mb)
    folder = out / name
    fns = family_codegen.model_functions(mb, controllers=True)  # built once: generated, then searched
    manifest = family_codegen.generate(mb, folder, family_proofs.verdicts(mb, claims), quadrature, fns=fns)
    eq = family_codegen.equilibria(mb, fns)
    (folder / "derivation_report.md").write_text(family_proofs.member_report(mb, claims, quadrature, eq))
    columns = {}
    for other in family.MEMBERS:
        path = out / other / "manifest.json"
        if path.exists():
            columns[other] = json.loads(path.read_text())["claims"]
    report_path = out / "derivation_report.md"
    head = report_path.read_text() if report_path.exists() else "# Derivation report\n"
    report_path.write_text(family_proofs.with_family_table(head, family_proofs.family_table(columns)))
    print(f"derive: {name}: {len(claims)} claims proved, threshold "
          f"{manifest['stability']['open_loop_threshold']}, {len(eq)} equilibria at k = 1, "
          f"{time.perf_counter() - t:.1f}s")
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m derive", description=__doc__)
    parser.add_argument("--out", type=Path, default=ROOT / "generated",
                        help="output folder (default: generated/)")
    parser.add_argument("--skip-proofs", action="store_true",
                        help="generate code without re-running the proofs (the report is kept)")
    parser.add_argument("--model", choices=list(family.MEMBERS),
                        help="derive and generate one member of the family into <out>/<model>/ "
                             "(default: the paper's model into <out>/, then every member)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.model:
        return 0 if derive_member(args.model, args.out) else 1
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
    for name in family.MEMBERS:  # the family (issue 21): generated/<model>/ each
        if not derive_member(name, args.out):
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
