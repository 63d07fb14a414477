#!/usr/bin/python3
"""A Python replica of the released M3VSNet network (MVSNet(refine=False) in the authors'
models/mvsnet.py, per docs/model.md and released-code-notes §1-3), for m3vs's cross-check test.

It builds the network with random weights and random BatchNorm statistics, runs it in eval mode on
a small random scene, and writes into OUT_DIR:
  release.ckpt  {'epoch', 'model' (DataParallel-style 'module.' keys), 'optimizer'}, as train.py
  inputs.pt     plain dict: imgs (1,V,3,H,W), intrinsics (1,V,3,3) at image resolution,
                extrinsics (1,V,4,4), depth_values (1,D), depth (1,H/4,W/4), confidence (1,H/4,W/4)
usage: /usr/bin/python3 tools/release_reference_model.py OUT_DIR
"""
import os
import sys

import torch
import torch.nn as nn
import torch.nn.functional as F


class ConvBnReLU(nn.Module):
    def __init__(self, cin, cout, k=3, s=1, p=1):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride=s, padding=p, bias=False)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)), inplace=True)


class ConvBnReLU3D(nn.Module):
    def __init__(self, cin, cout, k=3, s=1, p=1):
        super().__init__()
        self.conv = nn.Conv3d(cin, cout, k, stride=s, padding=p, bias=False)
        self.bn = nn.BatchNorm3d(cout)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)), inplace=True)


class FeatureNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv0 = ConvBnReLU(3, 8)
        self.conv1 = ConvBnReLU(8, 8)
        self.conv2 = ConvBnReLU(8, 16, 5, 2, 2)
        self.conv3 = ConvBnReLU(16, 16)
        self.conv4 = ConvBnReLU(16, 16)
        self.conv5 = ConvBnReLU(16, 32, 5, 2, 2)
        self.conv6 = ConvBnReLU(32, 32)
        self.conv7 = ConvBnReLU(32, 32)
        self.conv8 = ConvBnReLU(32, 64, 5, 2, 2)
        self.conv9 = ConvBnReLU(64, 64)
        self.conv10 = ConvBnReLU(64, 64)
        self.conv11 = ConvBnReLU(64, 128, 5, 2, 2)
        self.conv12 = nn.Conv2d(128, 64, 1)
        self.conv13 = nn.Conv2d(64, 32, 1)
        self.conv14 = nn.Conv2d(16, 32, 1)

    def forward(self, x):
        c2 = self.conv2(self.conv1(self.conv0(x)))
        c5 = self.conv5(self.conv4(self.conv3(c2)))
        c8 = self.conv8(self.conv7(self.conv6(c5)))
        c11 = self.conv11(self.conv10(self.conv9(c8)))
        u = F.interpolate(self.conv12(c11), scale_factor=2, mode="bilinear", align_corners=False)
        v = F.interpolate(self.conv13(u + c8), scale_factor=2, mode="bilinear", align_corners=False)
        w = F.interpolate(self.conv14(c2), scale_factor=0.5, mode="bilinear", align_corners=False)
        return c5 + v + w


def deconv(cin, cout):
    return nn.Sequential(
        nn.ConvTranspose3d(cin, cout, 3, padding=1, output_padding=1, stride=2, bias=False),
        nn.BatchNorm3d(cout), nn.ReLU(inplace=True))


class CostRegNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv0 = ConvBnReLU3D(32, 8)
        self.conv1 = ConvBnReLU3D(8, 16, s=2)
        self.conv2 = ConvBnReLU3D(16, 16)
        self.conv3 = ConvBnReLU3D(16, 32, s=2)
        self.conv4 = ConvBnReLU3D(32, 32)
        self.conv5 = ConvBnReLU3D(32, 64, s=2)
        self.conv6 = ConvBnReLU3D(64, 64)
        self.conv7 = deconv(64, 32)
        self.conv9 = deconv(32, 16)
        self.conv11 = deconv(16, 8)
        self.prob = nn.Conv3d(8, 1, 3, stride=1, padding=1)

    def forward(self, x):
        conv0 = self.conv0(x)
        conv2 = self.conv2(self.conv1(conv0))
        conv4 = self.conv4(self.conv3(conv2))
        x = self.conv6(self.conv5(conv4))
        x = conv4 + self.conv7(x)
        x = conv2 + self.conv9(x)
        x = conv0 + self.conv11(x)
        return self.prob(x)


def homo_warping(src_fea, src_proj, ref_proj, depth_values):
    batch, channels, height, width = src_fea.shape
    num_depth = depth_values.shape[1]
    with torch.no_grad():
        proj = torch.matmul(src_proj, torch.inverse(ref_proj))
        rot, trans = proj[:, :3, :3], proj[:, :3, 3:4]
        y, x = torch.meshgrid([torch.arange(0, height, dtype=torch.float32),
                               torch.arange(0, width, dtype=torch.float32)], indexing="ij")
        y, x = y.contiguous().view(height * width), x.contiguous().view(height * width)
        xyz = torch.stack((x, y, torch.ones_like(x))).unsqueeze(0).repeat(batch, 1, 1)
        rot_xyz = torch.matmul(rot, xyz)
        rot_depth_xyz = rot_xyz.unsqueeze(2).repeat(1, 1, num_depth, 1) * depth_values.view(batch, 1, num_depth, 1)
        proj_xyz = rot_depth_xyz + trans.view(batch, 3, 1, 1)
        proj_xy = proj_xyz[:, :2, :, :] / proj_xyz[:, 2:3, :, :]
        proj_x = proj_xy[:, 0, :, :] / ((width - 1) / 2) - 1
        proj_y = proj_xy[:, 1, :, :] / ((height - 1) / 2) - 1
        grid = torch.stack((proj_x, proj_y), dim=3)
    warped = F.grid_sample(src_fea, grid.view(batch, num_depth * height, width, 2), mode="bilinear",
                           padding_mode="zeros", align_corners=True)
    return warped.view(batch, channels, num_depth, height, width)


class MVSNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.feature = FeatureNet()
        self.cost_regularization = CostRegNet()

    def forward(self, imgs, proj_matrices, depth_values):
        imgs, projs = torch.unbind(imgs, 1), torch.unbind(proj_matrices, 1)
        num_depth, num_views = depth_values.shape[1], len(imgs)
        features = [self.feature(img) for img in imgs]
        ref_feature, src_features = features[0], features[1:]
        ref_proj, src_projs = projs[0], projs[1:]
        ref_volume = ref_feature.unsqueeze(2).repeat(1, 1, num_depth, 1, 1)
        volume_sum, volume_sq_sum = ref_volume, ref_volume ** 2
        for src_fea, src_proj in zip(src_features, src_projs):
            warped = homo_warping(src_fea, src_proj, ref_proj, depth_values)
            volume_sum = volume_sum + warped
            volume_sq_sum = volume_sq_sum + warped ** 2
        variance = volume_sq_sum.div_(num_views).sub_(volume_sum.div_(num_views).pow_(2))
        prob = F.softmax(self.cost_regularization(variance).squeeze(1), dim=1)
        depth = torch.sum(prob * depth_values.view(*depth_values.shape, 1, 1), 1)
        sum4 = 4 * F.avg_pool3d(F.pad(prob.unsqueeze(1), pad=(0, 0, 0, 0, 1, 2)), (4, 1, 1),
                                stride=1, padding=0).squeeze(1)
        idx = torch.sum(prob * torch.arange(num_depth, dtype=torch.float).view(1, -1, 1, 1), 1).long()
        idx = idx.clamp(0, num_depth - 1)
        conf = torch.gather(sum4, 1, idx.unsqueeze(1)).squeeze(1)
        return depth, conf


def rotation(axis, angle):
    axis = torch.tensor(axis, dtype=torch.float64)
    axis = axis / axis.norm()
    k = torch.tensor([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]],
                     dtype=torch.float64)
    return torch.matrix_exp(k * angle)


def main():
    out_dir = sys.argv[1]
    os.makedirs(out_dir, exist_ok=True)
    torch.manual_seed(7)
    model = MVSNet()
    with torch.no_grad():
        for name, t in model.state_dict().items():
            if name.endswith("running_mean"):
                t.copy_(torch.randn_like(t) * 0.1)
            elif name.endswith("running_var"):
                t.copy_(torch.rand_like(t) + 0.5)
            elif name.endswith("bn.weight") or name.endswith(".1.weight"):
                t.copy_(torch.rand_like(t) + 0.5)
            elif name.endswith("num_batches_tracked"):
                t.fill_(1234)
        # Sharper logits, so that the depth depends strongly on every layer.
        model.cost_regularization.prob.weight.mul_(30)
    model.eval()
    v, h, w, d = 3, 64, 96, 16
    imgs = torch.rand(1, v, 3, h, w)
    k = torch.tensor([[80.0, 0, 47.5], [0, 82.0, 31.5], [0, 0, 1]], dtype=torch.float64)
    extr = []
    for i in range(v):
        e = torch.eye(4, dtype=torch.float64)
        e[:3, :3] = rotation([0.2, 1.0, 0.1 * i], 0.05 * i)
        e[:3, 3] = torch.tensor([-0.4 * i, 0.1 * i, 0.05 * i], dtype=torch.float64)
        extr.append(e)
    extrinsics = torch.stack(extr).float().unsqueeze(0)
    intrinsics = k.float().expand(1, v, 3, 3).contiguous()
    depth_values = torch.linspace(4.0, 8.0, d).view(1, d)
    proj = extrinsics.clone()
    k4 = intrinsics.clone()
    k4[:, :, :2, :] = k4[:, :, :2, :] / 4
    proj[:, :, :3, :4] = torch.matmul(k4, extrinsics[:, :, :3, :4])
    with torch.no_grad():
        depth, conf = model(imgs, proj, depth_values)
    ckpt = {"epoch": 0, "model": {"module." + n: t for n, t in model.state_dict().items()},
            "optimizer": {}}
    torch.save(ckpt, os.path.join(out_dir, "release.ckpt"))
    torch.save({"imgs": imgs, "intrinsics": intrinsics, "extrinsics": extrinsics,
                "depth_values": depth_values, "depth": depth, "confidence": conf},
               os.path.join(out_dir, "inputs.pt"))
    n = sum(p.numel() for p in model.parameters())
    print("parameters %d" % n)


if __name__ == "__main__":
    main()
