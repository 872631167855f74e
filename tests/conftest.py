"""The suite's markers beyond pyproject's ``e2e`` and ``tui``, and ``e2e`` on every test under
``tests/e2e`` (so that ``-m "not e2e"`` leaves out every daemon session, marked or not)."""

from __future__ import annotations

from pathlib import Path

import pytest

E2E_DIR = Path(__file__).resolve().parent / "e2e"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "smoke: an end-to-end session .ci/run also runs on the oldest and newest Python and on the "
        "compiled build (beside every test that is neither e2e nor tui)",
    )


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if E2E_DIR in Path(item.path).resolve().parents:
            item.add_marker(pytest.mark.e2e)
