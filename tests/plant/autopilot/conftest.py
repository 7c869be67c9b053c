"""The MAVLink client every autopilot test over UDP talks to the plant through."""

from __future__ import annotations

from collections.abc import AsyncIterator

import pytest
from support.autopilot_client import Client


@pytest.fixture
async def client() -> AsyncIterator[Client]:
    client = await Client.open()
    yield client
    await client.close()
