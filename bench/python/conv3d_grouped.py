# Forward + backward of one 3-D convolution at the U-Net sizes of the 160x128 step: ATen as is
# (batch 1: slow_conv3d below 20480 values) against two input-channel groups summed (oneDNN).
# /usr/bin/python3 bench/python/conv3d_grouped.py
import torch, time
import torch.nn.functional as F
torch.set_num_threads(2)
torch.manual_seed(0)
def bench(f, n=20):
    for _ in range(3): f()
    t=time.perf_counter()
    for _ in range(n): f()
    return (time.perf_counter()-t)/n*1e3
shapes=[(8,16,48,32,40,2),(16,16,24,16,20,1),(16,32,24,16,20,2),(32,32,12,8,10,1),(32,64,12,8,10,2),(64,64,6,4,5,1)]
for ci,co,D,H,W,s in shapes:
    x=torch.randn(1,ci,D,H,W,requires_grad=True)
    w=torch.randn(co,ci,3,3,3,requires_grad=True)
    def plain():
        y=F.conv3d(x,w,stride=s,padding=1); y.backward(torch.ones_like(y))
    def grouped():
        wg=torch.cat([w[:,:ci//2],w[:,ci//2:]],0)
        y=F.conv3d(x,wg,stride=s,padding=1,groups=2); y=y[:,:co]+y[:,co:]; y.backward(torch.ones_like(y))
    def fwd_plain():
        with torch.no_grad(): F.conv3d(x,w,stride=s,padding=1)
    y1=F.conv3d(x,w,stride=s,padding=1)
    wg=torch.cat([w[:,:ci//2],w[:,ci//2:]],0)
    y2=F.conv3d(x,wg,stride=s,padding=1,groups=2); y2=y2[:,:co]+y2[:,co:]
    print(ci,co,D,H,W,s, "plain %.2f ms grouped %.2f ms fwdonly %.2f  maxdiff %.2e"%(bench(plain),bench(grouped),bench(fwd_plain),(y1-y2).abs().max()))
