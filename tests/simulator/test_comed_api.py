"""The ComEd-compatible API serves what ComEd serves, and nothing from the future."""

import json

import requests

from controller.core.prints import PricePoint
from simulator.world.comed_api import UNKNOWN_TYPE_BANNER, ComedApiServer

T0 = 1_717_200_000  # 2024-06-01T00:00:00Z (2024-05-31 19:00 CDT)


def test_feed_shape_and_the_simulated_now() -> None:
    points = [PricePoint((T0 + 300 * k) * 1000, k / 10) for k in range(1, 600)]
    now = {"t": T0 + 3600.0}
    with ComedApiServer(points, now_utc=lambda: now["t"]) as server:
        response = requests.get(server.base_url, params={"type": "5minutefeed"}, timeout=5)
        assert response.headers["Content-Type"].startswith("text/html")
        rows = json.loads(response.text)
        assert rows[0] == {"millisUTC": str((T0 + 3600) * 1000), "price": "1.2"}  # newest first
        assert len(rows) == 12 and all(isinstance(v, str) for r in rows for v in r.values())
        ranged = requests.get(
            server.base_url,
            params={"type": "5minutefeed", "datestart": "202405311900", "dateend": "202406010500"},
            timeout=5,
        ).json()
        assert len(ranged) == 12  # the future (after now) is not revealed
        now["t"] = T0 + 7200.0
        text = requests.get(
            server.base_url, params={"type": "5minutefeed", "format": "text"}, timeout=5
        ).text
        assert text.split(",")[0] == f"{(T0 + 7200) * 1000}:2.4"
        average = requests.get(
            server.base_url, params={"type": "currenthouraverage"}, timeout=5
        ).json()
        assert len(average) == 1
        banner = requests.get(server.base_url, params={"type": "bogus"}, timeout=5)
        assert banner.status_code == 200 and banner.text == UNKNOWN_TYPE_BANNER


def test_a_print_is_served_only_a_publication_delay_after_its_stamp() -> None:
    from controller.core.slots import DEFAULT_TIMING

    points = [PricePoint((T0 + 300 * k) * 1000, float(k)) for k in range(1, 40)]
    delay = DEFAULT_TIMING.publication_delay_s
    now = {"t": float(T0 + 3600 + delay - 1)}
    with ComedApiServer(points, now_utc=lambda: now["t"], publication_delay_s=delay) as server:

        def newest() -> str:
            rows = requests.get(server.base_url, params={"type": "5minutefeed"}, timeout=5).json()
            return str(rows[0]["millisUTC"])

        def ranged() -> int:
            params = {"type": "5minutefeed", "datestart": "202405311900", "dateend": "202406010300"}
            return len(requests.get(server.base_url, params=params, timeout=5).json())

        assert newest() == str((T0 + 3300) * 1000) and ranged() == 11  # 01:00Z not yet known
        now["t"] = float(T0 + 3600 + delay)
        assert newest() == str((T0 + 3600) * 1000) and ranged() == 12
        # the hour's running mean is of the current clock hour's known prints only
        now["t"] = float(T0 + 7200 + 60)
        average = requests.get(server.base_url, params={"type": "currenthouraverage"}, timeout=5)
        assert average.json()[0]["millisUTC"] == str((T0 + 6900) * 1000)


def test_start_stamped_prints_wait_for_their_interval_to_end() -> None:
    points = [PricePoint((T0 + 300 * k) * 1000, float(k)) for k in range(0, 24)]
    now = {"t": float(T0 + 3600 + 299)}
    with ComedApiServer(points, now_utc=lambda: now["t"], interval_stamp="start") as server:

        def newest() -> str:
            rows = requests.get(server.base_url, params={"type": "5minutefeed"}, timeout=5).json()
            return str(rows[0]["millisUTC"])

        assert newest() == str((T0 + 3300) * 1000)  # the 01:00 interval is still running
        now["t"] = float(T0 + 3600 + 300)
        assert newest() == str((T0 + 3600) * 1000)
