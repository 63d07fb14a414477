#!/usr/bin/python3
"""Convert a torchvision VGG16 checkpoint into the file m3vs loads for the feature-wise loss.

The output is what `torch.save(dict(vgg16.state_dict()), path)` writes (a zip-format pickle of a
plain dict of CPU float32 tensors), reduced to the 26 `features.*` tensors (the classifier is not
used by the loss; leaving it out saves ~470 MB). m3vs::loss::Vgg16Impl::LoadWeights reads it.

Accepted inputs (anything torch.load can read):
  * torchvision's own file, e.g. ~/.cache/torch/hub/checkpoints/vgg16-397923af.pth
    (a state dict with features.* and classifier.* keys);
  * a state dict of the whole model or of `model.features` (keys with or without "features.",
    optionally "module."-prefixed, e.g. from nn.DataParallel), also wrapped as
    {"state_dict": ...} or {"model": ...};
  * a pickled module: torchvision.models.vgg16 (full model) or its `features` Sequential.
Or, with --torchvision, build torchvision.models.vgg16 with ImageNet weights (this uses
torchvision's cache and downloads only if allowed to; the project machines cannot download).

Usage:
  /usr/bin/python3 tools/export_vgg16.py INPUT OUTPUT
  /usr/bin/python3 tools/export_vgg16.py --torchvision OUTPUT
"""
import argparse
import collections
import os
import sys

import torch

# torchvision cfgs["D"]: conv widths, "M" = max-pool; features[i] indices follow from it.
_CFG_D = [64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M"]


def expected_shapes():
    shapes = collections.OrderedDict()
    index, in_ch = 0, 3
    for c in _CFG_D:
        if c == "M":
            index += 1
            continue
        shapes[f"features.{index}.weight"] = (c, in_ch, 3, 3)
        shapes[f"features.{index}.bias"] = (c,)
        in_ch = c
        index += 2
    return shapes


def _load(path):
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except TypeError:  # torch < 1.13 has no weights_only
        return torch.load(path, map_location="cpu")


def to_state_dict(obj):
    """Any accepted input -> flat {name: tensor} as found (prefixes untouched)."""
    if isinstance(obj, torch.nn.Module):
        return obj.state_dict()
    if isinstance(obj, dict):
        for wrapper in ("state_dict", "model"):
            if wrapper in obj and isinstance(obj[wrapper], (dict, torch.nn.Module)):
                return to_state_dict(obj[wrapper])
        return obj
    raise SystemExit(f"error: expected a state dict or a module, got {type(obj).__name__}")


def normalise(state):
    """-> OrderedDict features.N.{weight,bias} -> float32 CPU tensor, checked against VGG16."""
    want = expected_shapes()
    out = collections.OrderedDict()
    for key, value in state.items():
        name = key[len("module."):] if key.startswith("module.") else key
        if name.startswith("classifier."):
            continue
        if not name.startswith("features."):
            name = "features." + name
        if not torch.is_tensor(value):
            raise SystemExit(f"error: value of {key!r} is not a tensor")
        out[name] = value.detach().to("cpu", torch.float32).contiguous()
    missing = [k for k in want if k not in out]
    unexpected = [k for k in out if k not in want]
    if missing or unexpected:
        raise SystemExit(f"error: not a torchvision VGG16 checkpoint: missing {missing[:3]} "
                         f"({len(missing)}), unexpected {unexpected[:3]} ({len(unexpected)})")
    for k, shape in want.items():
        if tuple(out[k].shape) != shape:
            raise SystemExit(f"error: {k} has shape {tuple(out[k].shape)}, VGG16 has {shape}")
    return collections.OrderedDict((k, out[k]) for k in want)


def save_atomically(obj, path):
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    tmp = os.path.join(directory, f".{os.path.basename(path)}.tmp-{os.getpid()}")
    try:
        torch.save(obj, tmp)  # zip format (default since torch 1.6)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("input", nargs="?", help="checkpoint to convert")
    parser.add_argument("output", help="file to write")
    parser.add_argument("--torchvision", action="store_true",
                        help="use torchvision.models.vgg16 with ImageNet weights as input")
    args = parser.parse_args(argv)
    if args.torchvision == (args.input is not None):
        parser.error("give exactly one of INPUT or --torchvision")
    if args.torchvision:
        import torchvision
        try:
            weights = torchvision.models.VGG16_Weights.IMAGENET1K_V1
            model = torchvision.models.vgg16(weights=weights)
        except AttributeError:  # torchvision < 0.13
            model = torchvision.models.vgg16(pretrained=True)
        state = model.state_dict()
    else:
        state = to_state_dict(_load(args.input))
    features = normalise(state)
    save_atomically(dict(features), args.output)
    print(f"wrote {len(features)} tensors to {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
