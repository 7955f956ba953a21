"""BagRecorder (the recorder's writer thread) on a full disk: a clear error, and what was flushed stays readable.

A 256 KiB tmpfs is mounted for the test when this process may mount (root in a container that
allows it); otherwise the write error is injected by making the storage file raise ENOSPC, which
exercises the same path.
"""

from __future__ import annotations

import errno
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.bag.codec import JointStateCodec
from dc_servo_friction.bag.errors import BagError
from dc_servo_friction.bag.recording import BagRecorder

JS = "sensor_msgs/msg/JointState"


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[tuple[Path, bool]]:
    """A directory on a 256 KiB tmpfs (True) or a plain directory (False: inject ENOSPC)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    mount = shutil.which("mount")
    ok = False
    if mount is not None:
        proc = subprocess.run(
            [mount, "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True, timeout=10, check=False
        )
        ok = proc.returncode == 0
    try:
        yield mnt, ok
    finally:
        if ok:
            done = subprocess.run(["umount", str(mnt)], capture_output=True, timeout=10, check=False)
            if done.returncode != 0:  # still busy: detach it so no mount outlives the test
                subprocess.run(["umount", "-l", str(mnt)], capture_output=True, timeout=10, check=False)


def _inject_enospc(rec: BagRecorder, after_bytes: int) -> None:
    """Make the MCAP file raise ENOSPC once ``after_bytes`` were written (fallback without tmpfs)."""
    storage = rec._writer.storage  # type: ignore[union-attr]
    real = storage.bio
    written = [0]

    class Full:
        def write(self, data: bytes) -> int:
            if written[0] + len(data) > after_bytes:
                raise OSError(errno.ENOSPC, "No space left on device")
            written[0] += len(data)
            return real.write(data)

        def __getattr__(self, name: str) -> object:
            return getattr(real, name)

    storage.bio = Full()


def test_disk_full_stops_with_a_clear_error_and_keeps_what_was_flushed(small_disk: tuple[Path, bool]) -> None:
    mnt, real_tmpfs = small_disk
    bag = mnt / "bag"
    rec = BagRecorder(bag, "mcap", {"format": "dc_servo_friction/1"}, flush_period_s=0.01)
    rec.start()
    if not real_tmpfs:
        _inject_enospc(rec, 200_000)
    codec = JointStateCodec()
    k = 0
    while not rec.failed.wait(0.0) and k < 100_000:
        stamp = k * 1_000_000
        rec.offer("/drive/state", JS, stamp, codec.encode(stamp, k * 1e-3, 0.0, 0.0))
        k += 1
        if k % 500 == 0:
            rec.failed.wait(0.02)  # let the writer thread flush: a run produces data over time
    assert rec.failed.is_set(), "the disk never filled up"
    with pytest.raises(BagError) as info:
        rec.close()
    text = str(info.value)
    assert "\n" not in text and "No space left on device" in text and str(bag) in text
    data = read_bag(bag, allow_truncated=True)
    n = data.counts["drive/state"]
    assert data.truncated and n > 500
    assert data.stamp_ns.tolist() == [j * 1_000_000 for j in range(n)]
    print(f"disk full ({'tmpfs 256 KiB' if real_tmpfs else 'injected ENOSPC'}): {k} offered, {n} readable")


def test_existing_output_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    with pytest.raises(BagError, match="exists already"):
        BagRecorder(bag)
    assert list(bag.iterdir()) == []
