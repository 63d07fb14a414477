# ATen grid_sample (bilinear, zeros, align_corners) forward and forward+backward at the feature
# loss sizes of the 160x128 step (images and VGG16 layers 8, 15, 22; 2 sources).
# /usr/bin/python3 bench/python/grid_sample_channels.py
import torch, time
import torch.nn.functional as F
torch.set_num_threads(2)
def bench(f, n=20):
    for _ in range(3): f()
    t=time.perf_counter()
    for _ in range(n): f()
    return (time.perf_counter()-t)/n*1e3
for (c,h,w) in [(3,128,160),(128,64,80),(256,32,40),(512,16,20)]:
    for dt in [torch.float32]:
        x=torch.randn(2,c,h,w).to(dt)
        g=(torch.rand(2,h,w,2)*2-1).to(dt).requires_grad_()
        def fwd():
            with torch.no_grad(): F.grid_sample(x,g,align_corners=True)
        def fb():
            y=F.grid_sample(x,g,align_corners=True); y.float().sum().backward()
        print(c,h,w,dt,"fwd %.2f ms fwd+bwd %.2f ms"%(bench(fwd),bench(fb)))
