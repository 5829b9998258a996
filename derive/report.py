"""The human-readable proof report, ``generated/derivation_report.md``."""

from __future__ import annotations

from derive.proofs import Claim


def render(claims: list[Claim]) -> str:
    """Markdown: one row per claim with its equation, method and verdict."""
    n_ok = sum(c.proved for c in claims)
    lines = [
        "# Derivation report",
        "",
        "Written by `python -m derive` (`make derive`). Each claim of the paper is checked as",
        "an identity: its residual must cancel to exactly 0 (symbolic), or stay below 1e-20 at",
        "every sample point in 30-digit arithmetic (numeric, where noted).",
        "",
        f"**{n_ok} of {len(claims)} claims proved.**",
        "",
        "| claim | equation | statement | method | result |",
        "|---|---|---|---|---|",
    ]
    for c in claims:
        verdict = "proved" if c.proved else "**FAILED**"
        if c.numeric_max is not None:
            verdict += f" (max residual {c.numeric_max:.1e})"
        lines.append(f"| `{c.name}` | {c.equation} | {c.statement} | {c.method} | {verdict} |")
    lines.append("")
    return "\n".join(lines)
