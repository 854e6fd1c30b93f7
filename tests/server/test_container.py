"""The built images, run from their mounted root filesystems (``podman run`` cannot start containers here).

``.ci/container`` builds the api and worker images of docker/Dockerfile with podman and runs this module with
``SHADOWMATCH_TEST_IMAGE`` (and ``SHADOWMATCH_TEST_WORKER_IMAGE``) naming them; elsewhere it skips. The api
image's CMD runs in a chroot of the image's root filesystem with the image's environment, user and working
directory (only the archive, the bind address 127.0.0.1 and the port differ), and answers /healthz, a tile,
/v1/match, the viewer and /docs; its HEALTHCHECK command passes; and the image holds no worker dependency.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from shadowmatch.core.tiles.tileformat import decode_tile
from shadowmatch.server.launch import ServerStartError, free_port, wait_ready
from tests.server.conftest import CENTER_LAT_DEG, CENTER_LON_DEG, make_test_archive
from tests.support.tooling import need

pytestmark = pytest.mark.container

WORKER_DISTRIBUTIONS = {"numba", "llvmlite", "trimesh", "shapely", "dask", "distributed", "scipy", "pyproj", "lxml",
                        "matplotlib", "mapbox_earcut", "fsspec"}


def _podman(*args: str, check: bool = True) -> str:
    r = subprocess.run(["podman", *args], capture_output=True, text=True, timeout=300)
    if check and r.returncode != 0:
        raise RuntimeError(f"podman {' '.join(args)}: {r.stderr.strip()}")
    return r.stdout.strip()


class Mounted:
    """A container created (not started) from ``image``, its root filesystem mounted read-write."""

    def __init__(self, image: str) -> None:
        self.image = image
        cfg = json.loads(_podman("image", "inspect", image))[0]
        self.config: dict[str, Any] = cfg.get("Config", {})
        # podman puts the health check beside Config (docker inside it)
        self.healthcheck: dict[str, Any] | None = cfg.get("Healthcheck") or self.config.get("Healthcheck")
        self.size_bytes = int(cfg.get("Size", 0))
        self.cid = _podman("create", image)
        self.root = Path(_podman("mount", self.cid))
        self._mounts: list[Path] = []

    def env(self) -> dict[str, str]:
        return dict(e.split("=", 1) for e in self.config.get("Env", []))

    def bind_system(self) -> None:
        """/proc and /dev inside the root filesystem, as a container runtime would provide them."""
        for sub, cmd in (("proc", ["mount", "-t", "proc", "proc"]), ("dev", ["mount", "--bind", "/dev"])):
            target = self.root / sub
            target.mkdir(exist_ok=True)
            subprocess.run([*cmd, str(target)], check=True)
            self._mounts.append(target)

    def command(self, argv: list[str], env: dict[str, str]) -> list[str]:
        """``argv`` run in the chroot as the image's user, in its working directory, with exactly ``env``."""
        user = self.config.get("User") or "0:0"
        workdir = self.config.get("WorkingDir") or "/"
        return ["chroot", f"--userspec={user}", str(self.root), "/usr/bin/env", "-i", "-C", workdir,
                *(f"{k}={v}" for k, v in env.items()), *argv]

    def site_packages(self) -> Path:
        found = sorted(self.root.glob("opt/venv/lib/python3*/site-packages"))
        assert found, f"no /opt/venv site-packages in {self.image}"
        return found[0]

    def distributions(self) -> set[str]:
        return {p.name.split("-")[0].lower() for p in self.site_packages().glob("*.dist-info")}

    def close(self) -> None:
        for m in reversed(self._mounts):
            subprocess.run(["umount", "-l", str(m)], check=False)
        with contextlib.suppress(RuntimeError):
            _podman("umount", self.cid)
        with contextlib.suppress(RuntimeError):
            _podman("rm", "-f", self.cid)


def _mounted(var: str) -> Iterator[Mounted]:
    image = os.environ.get(var)
    need("container", bool(image), f"set {var} to a built image (.ci/container builds them)")
    need("container", shutil.which("podman") is not None and os.geteuid() == 0, "needs podman, as root")
    assert image is not None
    m = Mounted(image)
    try:
        yield m
    finally:
        m.close()


@pytest.fixture(scope="module")
def api_image() -> Iterator[Mounted]:
    yield from _mounted("SHADOWMATCH_TEST_IMAGE")


@pytest.fixture(scope="module")
def worker_image() -> Iterator[Mounted]:
    yield from _mounted("SHADOWMATCH_TEST_WORKER_IMAGE")


def test_api_image_holds_core_and_server_only(api_image: Mounted, capsys: pytest.CaptureFixture[str]) -> None:
    dists = api_image.distributions()
    assert {"shadowmatch_core", "shadowmatch_server", "fastapi", "uvicorn", "numpy", "zstandard"} <= dists, dists
    assert not dists & WORKER_DISTRIBUTIONS, f"worker dependencies in the api image: {dists & WORKER_DISTRIBUTIONS}"
    assert "shadowmatch_worker" not in dists and "shadowmatch" not in dists
    static = api_image.site_packages() / "shadowmatch" / "server" / "static"
    assert (static / "viewer" / "viewer.js").is_file() and (static / "docs" / "swagger-ui-bundle.js").is_file()
    sp = sum(p.stat().st_size for p in api_image.site_packages().rglob("*") if p.is_file())
    with capsys.disabled():
        print(f"\napi image {api_image.image}: {api_image.size_bytes / 1e6:.1f} MB, site-packages {sp / 1e6:.1f} MB, "
              f"{len(dists)} distributions")


def test_api_image_command_serves_from_its_root_filesystem(api_image: Mounted, tmp_path: Path) -> None:
    cfg = api_image.config
    cmd = cfg["Cmd"]
    assert cmd[:2] == ["shadowmatch", "serve"]
    env = api_image.env()
    assert env["SHADOWMATCH_WORKERS"] == "1" and env["SHADOWMATCH_ARCHIVES"] == "/data/city.pmtiles"
    # the archive the image expects, where it expects it, readable by its user
    archive = make_test_archive(tmp_path / "city.pmtiles", points_per_side=32, n_az=72, seed=3)
    target = api_image.root / "data" / "city.pmtiles"
    shutil.copy(archive, target)
    uid, gid = (int(v) for v in (cfg.get("User") or "0:0").split(":"))
    os.chown(target, uid, gid)
    api_image.bind_system()
    port = free_port()
    env.update({"SHADOWMATCH_HOST": "127.0.0.1", "SHADOWMATCH_PORT": str(port)})  # loopback, a free port
    log = tmp_path / "server.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(api_image.command(cmd, env), stdout=out, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        try:
            wait_ready(f"{base}/healthz", proc=proc, timeout_s=60)
        except ServerStartError as exc:
            pytest.fail(f"the image's CMD did not serve /healthz: {exc}\n{log.read_text()[-3000:]}")
        with httpx.Client(base_url=base, timeout=30) as c:
            assert c.get("/healthz").json() == {"status": "ok"}
            assert c.get("/readyz").json()["status"] == "ready"
            ds = c.get("/v1/datasets").json()["datasets"]
            assert [d["id"] for d in ds] == ["city"]
            m = c.get("/v1/datasets/city/tiles", params={"bbox": ",".join(map(str, ds[0]["bounds"]))}).json()
            t = m["tiles"][0]
            r = c.get(f"/v1/datasets/city/tiles/{t['z']}/{t['x']}/{t['y']}")
            assert r.status_code == 200 and r.headers["content-type"] == "application/vnd.shadowmatch.tile"
            assert decode_tile(r.content).tile == (t["z"], t["x"], t["y"])
            epoch = {"utc": "2021-05-19T02:30:00Z",
                     "fix": {"lat_deg": CENTER_LAT_DEG, "lon_deg": CENTER_LON_DEG, "accuracy_m": 10.0},
                     "satellites": [{"constellation": "G", "prn": i + 1, "az_deg": float(az), "el_deg": float(el),
                                     "cn0_dbhz": 45.0 if tr else None, "tracked": tr}
                                    for i, (az, el, tr) in enumerate([(0, 60, True), (90, 20, False), (180, 45, True),
                                                                      (270, 15, False), (30, 75, True),
                                                                      (200, 30, True), (120, 35, False)])]}
            r = c.post("/v1/match", json={"epoch": epoch})
            assert r.status_code == 200, r.text
            assert r.json()["ok"] is True and r.json()["n_candidates"] > 0
            # the viewer and the offline docs were built into the image
            assert c.get("/", headers={"Accept": "text/html"}).status_code == 200
            assert c.get("/static/viewer/viewer.js").status_code == 200
            assert c.get("/docs").status_code == 200
        # the image's HEALTHCHECK, as the engine would run it: in the container, as its user
        assert api_image.healthcheck, "no HEALTHCHECK in the image (build with --format docker)"
        hc = api_image.healthcheck["Test"]
        assert hc[0] == "CMD"
        h = subprocess.run(api_image.command(hc[1:], env), capture_output=True, timeout=30)
        assert h.returncode == 0, h.stderr.decode()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    lines = [ln for ln in log.read_text().splitlines() if ln.strip()]
    assert lines and all(ln.startswith("{") for ln in lines), lines[:3]  # JSON logs, as the image says


def test_worker_image_has_the_builder(worker_image: Mounted, capsys: pytest.CaptureFixture[str]) -> None:
    dists = worker_image.distributions()
    assert {"shadowmatch_core", "shadowmatch_worker", "numba", "trimesh", "shapely"} <= dists, dists
    assert "shadowmatch_server" not in dists and "fastapi" not in dists
    env = worker_image.env()
    r = subprocess.run(worker_image.command(["shadowmatch", "build", "--help"], env), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and "--synthetic" in r.stdout, r.stderr
    with capsys.disabled():
        print(f"\nworker image {worker_image.image}: {worker_image.size_bytes / 1e6:.1f} MB, {len(dists)} distributions")


def test_images_keep_no_wheel_layer_and_carry_oci_labels(api_image: Mounted, worker_image: Mounted) -> None:
    """The wheels came in through a bind mount (no layer holds them, none is left in the filesystem), and the
    OCI labels are set."""
    for img, title in ((api_image, "shadowmatch-api"), (worker_image, "shadowmatch-worker")):
        history = json.loads(_podman("history", "--format", "json", img.image))
        created = [str(h.get("CreatedBy") or h.get("created_by") or "") for h in history]
        assert not any("COPY" in c and "/wheels" in c for c in created), created
        assert not (img.root / "wheels").exists() or not any((img.root / "wheels").iterdir())
        labels = img.config.get("Labels") or {}
        assert labels.get("org.opencontainers.image.title") == title, labels
        assert labels.get("org.opencontainers.image.licenses") == "Apache-2.0"
        assert labels.get("org.opencontainers.image.version") == "0.1.0"
        assert labels.get("org.opencontainers.image.revision") not in (None, "")
        assert labels.get("org.opencontainers.image.base.name")
