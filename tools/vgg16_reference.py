#!/usr/bin/python3
"""Writes the fixtures of the C++ VGG16 cross-check (loss_test, Vgg16CrossCheck) into OUT_DIR.

  raw_features.pt  model.features.state_dict() of a seeded random torchvision VGG16 (an OrderedDict
                   with keys "0.weight", ...: the unprefixed form)
  exported.pt      raw_features.pt converted by export_vgg16.main (the CLI's code path, run in
                   this process to import torch only once)
  reference.pt     {"input": (2, 3, 64, 96) in [0, 1], "out8", "out15", "out22", "out29"}: the
                   outputs of features[:i + 1] on the ImageNet-normalised input (torchvision's
                   own modules, no m3vs code)

Usage: /usr/bin/python3 tools/vgg16_reference.py OUT_DIR [SEED]
"""
import os
import sys

import torch
import torchvision

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import export_vgg16  # noqa: E402


def main(out_dir, seed):
    torch.manual_seed(seed)
    # torchvision's VGG16 `features` (cfgs["D"]) with torchvision's init, without building the
    # 120M-parameter classifier (same modules as torchvision.models.vgg16().features).
    vgg = torchvision.models.vgg
    features = vgg.make_layers(vgg.cfgs["D"], batch_norm=False).eval()
    for m in features.modules():
        if isinstance(m, torch.nn.Conv2d):
            torch.nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            torch.nn.init.constant_(m.bias, 0)
    os.makedirs(out_dir, exist_ok=True)
    state = features.state_dict()
    torch.save(state, os.path.join(out_dir, "raw_features.pt"))
    x = torch.rand(2, 3, 64, 96)
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    y = (x - mean) / std
    ref = {"input": x}
    with torch.no_grad():
        for i, layer in enumerate(features):
            y = layer(y)
            if i in (8, 15, 22, 29):
                ref[f"out{i}"] = y.clone()
    torch.save(ref, os.path.join(out_dir, "reference.pt"))
    return export_vgg16.main([os.path.join(out_dir, "raw_features.pt"),
                              os.path.join(out_dir, "exported.pt")])


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) == 3 else 0))
