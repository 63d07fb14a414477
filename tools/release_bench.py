#!/usr/bin/python3
"""Times the released M3VSNet's inference forward or training step on this machine, for
scripts/bench-vs-release.sh (issue 15): the same sizes as `m3vs bench`, random weights and inputs.

The network is tools/release_reference_model.py's replica of the release's MVSNet(refine=False)
(the cross-checked one); --release-code PATH uses the authors' own models/mvsnet.py instead. The
training step is the release's train.py step at batch 1: forward in train mode, the normal-depth
pass that the release computes and logs (compute_normal_by_depth / compute_depth_by_normal, as
re-created in tools/release_reference_loss.py), VGG16 features 0..22 of every view under no_grad
(random weights: the speed does not depend on them), mvsnet_loss (tools/release_reference_loss.py),
backward and Adam.

usage: /usr/bin/python3 tools/release_bench.py --mode inference|train [--width 640 --height 512
       --num-depth 192 --views 3 --iters 1 --warmup 1 --threads 2 --release-code DIR --json OUT]
Prints one JSON object (seconds per call, the mean of --iters, and the peak RSS in bytes).
"""
import argparse
import json
import os
import resource
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import release_reference_loss as rloss  # noqa: E402
import release_reference_model as rmodel  # noqa: E402


def vgg16_features_22():
    """torchvision's vgg16().features[:23] (relu2_2 = 8, relu3_3 = 15, relu4_3 = 22)."""
    cfg = [64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512]
    layers, cin = [], 3
    for c in cfg:
        if c == "M":
            layers.append(nn.MaxPool2d(2, 2))
        else:
            layers += [nn.Conv2d(cin, c, 3, padding=1), nn.ReLU(inplace=True)]
            cin = c
    return nn.Sequential(*layers)


def vgg_outputs(vgg, img):
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    x, out = (img - mean) / std, {}
    for i, layer in enumerate(vgg):
        x = layer(x)
        if i in (8, 15, 22):
            out[i] = x
    return out


def make_scene(v, h, w, d):
    imgs = torch.rand(1, v, 3, h, w)
    k = torch.tensor([[0.8 * w, 0, w / 2], [0, 0.8 * w, h / 2], [0, 0, 1]])
    extr = torch.eye(4).repeat(1, v, 1, 1)
    for i in range(v):
        extr[0, i, 0, 3] = -0.1 * i
    intr = k.expand(1, v, 3, 3).contiguous()
    depth_values = torch.linspace(2.0, 4.0, d).view(1, d)
    proj = extr.clone()
    k4 = intr.clone()
    k4[:, :, :2, :] /= 4
    proj[:, :, :3, :4] = torch.matmul(k4, extr[:, :, :3, :4])
    return imgs, intr, extr, proj, depth_values


def depth_of(out):
    return out["depth"] if isinstance(out, dict) else out[0]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--mode", choices=["inference", "train"], default="inference")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=512)
    p.add_argument("--num-depth", type=int, default=192)
    p.add_argument("--views", type=int, default=3)
    p.add_argument("--iters", type=int, default=1)
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--release-code", default="", help="the authors' repository (models/mvsnet.py)")
    p.add_argument("--json", default="")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(1)
    if a.release_code:
        sys.path.insert(0, a.release_code)
        from models.mvsnet import MVSNet  # noqa: E402  (the authors' code)
        net, source = MVSNet(refine=False), "authors' models/mvsnet.py at " + a.release_code
    else:
        net, source = rmodel.MVSNet(), "tools/release_reference_model.py (replica)"
    imgs, intr, extr, proj, dv = make_scene(a.views, a.height, a.width, a.num_depth)
    if a.mode == "inference":
        net.eval()

        def call():
            with torch.no_grad():
                depth_of(net(imgs, proj, dv))
    else:
        net.train()
        vgg = vgg16_features_22().eval()
        opt = torch.optim.Adam(net.parameters(), lr=1e-3, betas=(0.9, 0.999), weight_decay=0.0)
        k4 = intr.clone()
        k4[:, :, :2, :] /= 4

        def call():
            opt.zero_grad()
            depth = depth_of(net(imgs, proj, dv))
            with torch.no_grad():  # the release computes and logs these, outside the loss
                normal = rloss.release_normals(depth.detach(), k4[:, 0])
                rloss.release_refine(depth.detach(), normal, k4[:, 0], imgs[:, 0, :, 1::4, 1::4])
                per_view = [vgg_outputs(vgg, imgs[:, i]) for i in range(a.views)]
            feats = {L: torch.stack([f[L] for f in per_view], 1) for L in (8, 15, 22)}
            loss = rloss.release_loss(imgs, intr, extr, depth, feats)["total"]
            loss.backward()
            opt.step()
    for _ in range(a.warmup):
        call()
    t = time.perf_counter()
    for _ in range(a.iters):
        call()
    seconds = (time.perf_counter() - t) / a.iters
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    result = {"program": "release", "source": source, "mode": a.mode, "width": a.width,
              "height": a.height, "num_depth": a.num_depth, "views": a.views,
              "threads": torch.get_num_threads(), "torch": torch.__version__,
              "iters": a.iters, "seconds": seconds, "peak_rss_bytes": peak}
    text = json.dumps(result)
    print(text)
    if a.json:
        tmp = a.json + ".tmp"
        with open(tmp, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, a.json)


if __name__ == "__main__":
    main()
