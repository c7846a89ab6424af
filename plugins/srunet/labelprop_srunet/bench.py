"""Benchmark of the torch-only sparse convolution and SRU-Net, optionally against spconv 2.3.8.

``run()`` voxelises one deterministic synthetic scan to exactly ``num_voxels``
voxels (the voxels nearest the sensor of a ray-cast street scene at 0.05 m) and
times, with the kernel maps cached as in a network (spconv: same ``indice_key``):

* kernel-map build (submanifold 3x3x3 at stride 1);
* one submanifold 3x3x3 layer 32->32 and 64->64, forward (and forward+backward for
  the torch path; spconv's CPU build has no backward, it asks for a CUDA stream);
* a whole SRU-Net (MinkUNet18, 19 classes, eval) forward including its kernel maps.

spconv is never a dependency: when ``import spconv.pytorch`` fails the comparison
is skipped with a message. The same layer shapes and weights are used for both,
and the outputs are compared numerically. Timings alternate between the two
implementations and report the minimum and the median of ``repeats`` runs.

Usage: ``python -m labelprop_srunet.bench [num_voxels]``.
"""

from __future__ import annotations

import logging
import os
import statistics
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np
import torch
from torch import nn

from labelprop_srunet.network import MinkUNet, count_parameters
from labelprop_srunet.sparse import SparseBatchNorm, SparseConv3d, SparseConvTranspose3d, SparseTensor
from labelprop_srunet.synthetic import synthetic_scan

log = logging.getLogger(__name__)


def benchmark_voxels(num_voxels: int, seed: int = 0, voxel_size: float = 0.05) -> torch.Tensor:
    """``(num_voxels, 4)`` int64 unique ``(0, x, y, z)`` voxels of a synthetic scan, >= 0."""
    points = synthetic_scan(max(2 * num_voxels, 1000), seed=seed)
    grid = np.unique(np.floor(points / voxel_size).astype(np.int64), axis=0)
    if len(grid) < num_voxels:
        points = synthetic_scan(8 * num_voxels, seed=seed)
        grid = np.unique(np.floor(points / voxel_size).astype(np.int64), axis=0)
    order = np.argsort(np.linalg.norm(grid.astype(np.float64), axis=1), kind="stable")
    grid = grid[order[:num_voxels]]
    grid -= grid.min(axis=0)
    return torch.from_numpy(np.concatenate([np.zeros((len(grid), 1), np.int64), grid], axis=1))


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class _Peak:
    """Peak memory of a block: CUDA allocator peak, or the process peak RSS increase on CPU (Linux)."""

    def __init__(self, device: torch.device) -> None:
        self.device = device
        self.mib: Optional[float] = None

    def __enter__(self) -> "_Peak":
        if self.device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(self.device)
            self.base = torch.cuda.memory_allocated(self.device)
        else:
            self.base = _rss_kib("VmRSS")
            try:  # writing 5 resets the process's peak RSS (VmHWM) on Linux
                with open("/proc/self/clear_refs", "w") as fh:
                    fh.write("5")
            except OSError:
                self.base = None
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.device.type == "cuda":
            self.mib = (torch.cuda.max_memory_allocated(self.device) - self.base) / 2 ** 20
        elif self.base is not None:
            peak = _rss_kib("VmHWM")
            self.mib = None if peak is None else max(peak - self.base, 0) / 1024


def _rss_kib(field: str) -> Optional[int]:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _time(fns: Dict[str, Callable[[], Any]], repeats: int, device: torch.device) -> Dict[str, Dict[str, float]]:
    """Warm each function once, then alternate them ``repeats`` times; ms min / median."""
    for fn in fns.values():
        fn()
    times: Dict[str, List[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            _sync(device)
            t0 = time.perf_counter()
            fn()
            _sync(device)
            times[name].append((time.perf_counter() - t0) * 1e3)
    return {name: {"min_ms": min(v), "median_ms": statistics.median(v)} for name, v in times.items()}


def _peak(fn: Callable[[], Any], device: torch.device) -> Optional[float]:
    with _Peak(device) as p:
        fn()
    return p.mib


# ---------------------------------------------------------------------------------------
# spconv mirror (only built when spconv is importable)
# ---------------------------------------------------------------------------------------
def _spconv_weight(w: torch.Tensor) -> torch.Tensor:
    """Ours ``(K, C_in, C_out)`` -> spconv 2.x ``(C_out, k, k, k, C_in)`` (KRSC).

    spconv 2.3.8's 1x1 fast path ignores that layout and reads the same memory as
    ``(C_in, C_out)`` (``weight.view(in_channels, out_channels)``), so 1x1 weights are
    stored that way.
    """
    if w.shape[0] == 1:
        return w.detach()[0].contiguous().view(w.shape[2], 1, 1, 1, w.shape[1])
    k = round(w.shape[0] ** (1 / 3))
    return w.detach().reshape(k, k, k, w.shape[1], w.shape[2]).permute(4, 0, 1, 2, 3).contiguous()


def _spconv_net(spconv: Any, net: MinkUNet) -> Callable[[Any], torch.Tensor]:
    """A function running ``net``'s architecture and weights with spconv layers."""
    convs: Dict[int, Any] = {}

    def conv(m: nn.Module, level: int) -> Any:
        if id(m) in convs:
            return convs[id(m)]
        if isinstance(m, SparseConvTranspose3d):
            s = spconv.SparseInverseConv3d(m.in_channels, m.out_channels, 2, indice_key=f"down{level}", bias=False)
        elif m.stride == 2:
            s = spconv.SparseConv3d(m.in_channels, m.out_channels, 2, 2, indice_key=f"down{level}", bias=False)
        else:
            s = spconv.SubMConv3d(m.in_channels, m.out_channels, m.kernel_size, indice_key=f"subm{level}k{m.kernel_size}",
                                  bias=m.bias is not None)
        with torch.no_grad():
            s.weight.copy_(_spconv_weight(m.weight))
            if m.bias is not None:
                s.bias.copy_(m.bias)
        convs[id(m)] = s.to(m.weight.device)
        return convs[id(m)]

    def bn(m: SparseBatchNorm, x: Any) -> Any:
        return x.replace_feature(nn.BatchNorm1d.forward(m, x.features))

    def relu(x: Any) -> Any:
        return x.replace_feature(torch.relu(x.features))

    def block(b: nn.Module, x: Any, level: int) -> Any:
        out = relu(bn(b.bn1, conv(b.conv1, level)(x)))
        out = bn(b.bn2, conv(b.conv2, level)(out))
        skip = x if b.downsample is None else bn(b.downsample[1], conv(b.downsample[0], level)(x))
        return relu(out.replace_feature(out.features + skip.features))

    def stage(seq: nn.Sequential, x: Any, level: int) -> Any:
        for b in seq:
            x = block(b, x, level)
        return x

    def forward(x: Any, trace: Optional[Dict[str, Any]] = None) -> torch.Tensor:
        trace = {} if trace is None else trace
        out = trace["stem"] = relu(bn(net.stem.bn, conv(net.stem.conv, 0)(x)))
        skips = [out]
        for level, (down, enc) in enumerate(zip(net.down, net.enc), start=1):
            out = trace[f"enc{level - 1}"] = stage(enc, relu(bn(down.bn, conv(down.conv, level)(out))), level)
            skips.append(out)
        skips.pop()
        for i, (up, dec) in enumerate(zip(net.up, net.dec)):
            level = 4 - i
            skip = skips.pop()
            out = trace[f"up{i}"] = relu(bn(up.bn, conv(up.conv, level)(out)))
            out = out.replace_feature(torch.cat([out.features, skip.features], dim=1))
            out = trace[f"dec{i}"] = stage(dec, out, level - 1)
        return conv(net.final, 0)(out).features

    return forward


def _import_spconv() -> Tuple[Any, str]:
    try:
        import spconv.pytorch as spconv  # noqa: F401  (optional, benchmark only)
        import spconv as spconv_root

        return spconv, str(getattr(spconv_root, "__version__", "?"))
    except Exception as err:  # absent or broken: the benchmark still runs the torch path
        return None, f"{type(err).__name__}: {err}"


# ---------------------------------------------------------------------------------------
def run(num_voxels: int = 100_000, device: str = "cpu", compare_spconv: bool = True, repeats: int = 5,
        seed: int = 0, num_classes: int = 19, network_repeats: int = 2, threads: Optional[int] = None) -> Dict[str, Any]:
    """Time the torch-only sparse conv (and spconv when importable); returns the figures.

    ``threads``: torch intra-op threads for the run (restored afterwards); None keeps the current setting.

    Returns a dict with ``setup`` (voxels, threads, load average, device), ``kmap``,
    ``layer_32``, ``layer_64``, ``network`` entries: ``torch`` / ``spconv`` timings
    (``min_ms`` / ``median_ms``), ``ratio`` (torch / spconv, on the minima),
    ``peak_mib``, ``max_abs_diff`` between the two outputs; ``spconv`` holds the
    version or why the comparison was skipped.
    """
    before = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(int(threads))
    try:
        return _run(num_voxels, torch.device(device), compare_spconv, repeats, seed, num_classes, network_repeats)
    finally:
        torch.set_num_threads(before)


def _run(num_voxels: int, dev: torch.device, compare_spconv: bool, repeats: int, seed: int, num_classes: int,
         network_repeats: int) -> Dict[str, Any]:
    torch.manual_seed(seed)
    coords = benchmark_voxels(num_voxels, seed=seed).to(dev)
    n = len(coords)
    margin = MinkUNet(1, 1).margin
    result: Dict[str, Any] = {
        "setup": {"voxels": n, "device": str(dev), "threads": torch.get_num_threads(),
                  "loadavg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
                  "torch": torch.__version__, "repeats": repeats},
    }
    spconv, sp_info = _import_spconv() if compare_spconv else (None, "comparison disabled")
    if spconv is None:
        log.warning("spconv comparison skipped (%s); install spconv==2.3.8 in a throwaway environment to compare", sp_info)
    result["spconv"] = sp_info if spconv is None else f"spconv {sp_info}"
    # spconv sizes strided outputs like dense convs (floor((D - 2) / 2) + 1): pad the grid to a
    # multiple of 16 so that no boundary voxel is dropped at any of the 4 down-samplings
    shape = (((coords[:, 1:].max(dim=0).values + 16) // 16) * 16).tolist()
    sp_idx = coords.to(torch.int32)

    def sp_tensor(feats: torch.Tensor) -> Any:
        return spconv.SparseConvTensor(feats, sp_idx, shape, 1)

    # kernel map
    st0 = SparseTensor.from_coords(coords, torch.zeros(n, 1, device=dev), margin=margin)
    shifted = coords.clone()
    shifted[:, 1:] += margin
    order = torch.argsort(st0.context.layout.pack(shifted))  # input row of each key-ordered voxel
    kmap_fns: Dict[str, Callable[[], Any]] = {"torch": lambda: SparseTensor.from_coords(
        coords, torch.zeros(n, 1, device=dev), margin=margin).context.submanifold_map((1, ""), 3)}
    result["kmap"] = _time(kmap_fns, repeats, dev)
    result["kmap"]["pairs_per_voxel"] = st0.context.submanifold_map((1, ""), 3).num_pairs / max(n, 1)

    with torch.no_grad():
        for c in (32, 64):
            conv = SparseConv3d(c, c, 3).to(dev)
            feats = torch.randn(n, c, device=dev)
            x = SparseTensor(feats[order], (1, ""), st0.context)  # rows in key order
            fns: Dict[str, Callable[[], Any]] = {"torch": lambda: conv(x)}
            entry: Dict[str, Any] = {}
            if spconv is not None:
                sconv = spconv.SubMConv3d(c, c, 3, bias=False, indice_key="subm0").to(dev)
                sconv.weight.copy_(_spconv_weight(conv.weight))
                xs = sconv(sp_tensor(feats))  # builds and caches the pairs under the indice key
                xs = xs.replace_feature(feats)
                fns["spconv"] = lambda: sconv(xs)
                ref = sconv(xs).features
                entry["max_abs_diff"] = float((conv(x).feats - ref[order]).abs().max())
                # spconv's CPU kernels are not reproducible with > 1 thread: show it
                entry["spconv_rerun_max_abs_diff"] = float((sconv(xs).features - ref).abs().max())
            entry.update(_time(fns, repeats, dev))
            entry["peak_mib"] = {name: _peak(fn, dev) for name, fn in fns.items()}
            if spconv is not None:
                entry["ratio"] = entry["torch"]["min_ms"] / entry["spconv"]["min_ms"]
            result[f"layer_{c}"] = entry
    # forward + backward of the torch layer (spconv CPU has no backward)
    for c in (32, 64):
        conv = SparseConv3d(c, c, 3).to(dev)
        x = SparseTensor(torch.randn(n, c, device=dev, requires_grad=True), (1, ""), st0.context)

        def fwd_bwd() -> None:
            conv(x).feats.sum().backward()

        result[f"layer_{c}"]["torch_fwd_bwd"] = _time({"torch": fwd_bwd}, repeats, dev)["torch"]

    # the whole network, kernel maps included (fresh context per call, as in inference)
    net = MinkUNet(1, num_classes).to(dev).eval()
    feats1 = torch.ones(n, 1, device=dev)
    entry = {"params": count_parameters(net)}
    with torch.no_grad():
        fns = {"torch": lambda: net(SparseTensor.from_coords(coords, feats1, margin=margin))}
        if spconv is not None:
            sp_forward = _spconv_net(spconv, net)
            fns["spconv"] = lambda: sp_forward(sp_tensor(feats1))
            ours = net(SparseTensor.from_coords(coords, feats1, margin=margin))
            theirs = sp_forward(sp_tensor(feats1))
            entry["max_abs_diff"] = float((ours - theirs[order]).abs().max())
            entry["max_abs_logit"] = float(theirs.abs().max())
        entry.update(_time(fns, network_repeats, dev))
        entry["peak_mib"] = {name: _peak(fn, dev) for name, fn in fns.items()}
    if spconv is not None:
        entry["ratio"] = entry["torch"]["min_ms"] / entry["spconv"]["min_ms"]
    result["network"] = entry
    _report(result)
    return result


def _report(r: Dict[str, Any]) -> None:
    s = r["setup"]
    log.info("srunet bench: %d voxels on %s, %d threads, load %.2f, %s", s["voxels"], s["device"], s["threads"],
             s["loadavg_1min"] or -1, r["spconv"])
    log.info("kmap subm3 build: torch %.1f ms (%.2f pairs/voxel)", r["kmap"]["torch"]["min_ms"], r["kmap"]["pairs_per_voxel"])
    for key in ("layer_32", "layer_64", "network"):
        e = r[key]
        line = f"{key}: torch {e['torch']['min_ms']:.1f} ms (median {e['torch']['median_ms']:.1f})"
        if "spconv" in e:
            line += (f", spconv {e['spconv']['min_ms']:.1f} ms (median {e['spconv']['median_ms']:.1f}), "
                     f"ratio {e['ratio']:.2f}x, max |torch - spconv| {e['max_abs_diff']:.2e}")
            if "spconv_rerun_max_abs_diff" in e:
                line += f", max |spconv - spconv rerun| {e['spconv_rerun_max_abs_diff']:.2e}"
        if "torch_fwd_bwd" in e:
            line += f", torch fwd+bwd {e['torch_fwd_bwd']['min_ms']:.1f} ms"
        line += f", peak MiB {e['peak_mib']}"
        log.info(line)


def main(argv: Optional[List[str]] = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    run(num_voxels=int(argv[0]) if argv else 100_000, device=argv[1] if len(argv) > 1 else "cpu",
        threads=int(argv[2]) if len(argv) > 2 else None)


if __name__ == "__main__":
    main()
