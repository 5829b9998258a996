"""q_sv is remembered next to the compiled library, and a damaged memo only costs a search."""

import json

from sipctl import presets
from sipctl.model import generated
from sipctl.params import PhysicalParams


def test_q_sv_is_remembered_on_disk_and_a_damaged_memo_is_recomputed(tmp_path, monkeypatch):
    generated.function("sip_static")  # loaded from the usual cache before the memo moves to tmp_path
    monkeypatch.setenv("SIPCTL_CACHE", str(tmp_path))
    params = PhysicalParams()
    memo = tmp_path / generated.manifest()["content_hash"][:16] / "side_equilibria.json"
    first = presets.q_sv.__wrapped__(params)
    assert abs(first[0] + 6.18754) < 1e-4 and abs(first[1] - 6.87202) < 1e-4  # docs/model.md
    assert memo.is_file()
    assert list(json.loads(memo.read_text()).values()) == [list(first)]
    memo.write_text(json.dumps({json.dumps(list(params.vector())): [1.0, 2.0]}))
    assert presets.q_sv.__wrapped__(params) == (1.0, 2.0)  # read back, not searched again
    memo.write_text("{not json")
    assert presets.q_sv.__wrapped__(params) == first
