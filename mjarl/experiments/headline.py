"""The campaign report's headline (issue 34): collisions where the follower was at fault and a careful
driver would have prevented them, with the raw counts and a 95 % Wilson interval beside each share."""

from __future__ import annotations

from mjarl.testing.rate_estimates import format_proportion

CAREFUL = "ref_r157"
"""The careful driver of the headline: UN R157's careful and competent driver (`mjarl.agents.zoo.references`)."""


def _preventable(analysis: dict, reference: str) -> bool | None:
    """Whether `reference` prevents the case (None for an analysis from before references, format < 3)."""
    verdict = (analysis.get("references") or {}).get(reference)
    return None if verdict is None else bool(verdict["preventable"])


def headline(analysed: dict | None, collisions: int) -> str:
    """The headline paragraph from the analysed cases (`mjarl.experiments.modes`' result) of a campaign
    with `collisions` collisions in all."""
    if not analysed or not analysed.get("cases"):
        return (f"**Follower at fault and preventable by a careful driver: 0 cases** ({collisions} collisions, "
                "none analysed).")
    cases = [c["analysis"] for c in analysed["cases"]]
    n = len(cases)
    refs = sorted({r for a in cases for r in (a.get("references") or {})}, key=lambda r: (r != CAREFUL, r))
    at_fault = [a for a in cases if a["follower_at_fault"]]
    both = sum(bool(_preventable(a, CAREFUL)) for a in at_fault)
    known = sum(_preventable(a, CAREFUL) is not None for a in cases)
    lines = [f"**Follower at fault and preventable by a careful driver (UN R157's careful and competent driver, "
             f"`{CAREFUL}`): {format_proportion(both, n)} of the analysed cases.**", "",
             f"Raw counts: {collisions} collisions, {n} analysed; follower at fault (RSS, nominal) in "
             f"{format_proportion(len(at_fault), n)}"]
    for r in refs:
        prevented = sum(bool(_preventable(a, r)) for a in cases)
        mitigated = sum(bool((a.get("references") or {}).get(r, {}).get("mitigated")) for a in cases)
        lines[-1] += f"; preventable by `{r}` in {format_proportion(prevented, n)}, mitigated in {mitigated}"
    if known < n:
        lines[-1] += f"; {n - known} analyses predate the reference drivers (re-run `mjarl analyze`)"
    return "\n".join(lines) + "."
