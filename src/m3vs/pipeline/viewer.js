// m3vs point-cloud viewer (OUT/viewer/viewer.js, written by m3vs from the copy built into the
// library). A software renderer on a 2D canvas with a z-buffer: it needs no GPU (it draws in
// headless Chromium) and no network (the page works from file://). The data comes from
// viewer/cloud.js, loaded before this file: window.M3VS_CLOUD (format in docs/report.md).
// Controls: drag to orbit, shift-drag or right-drag to pan, wheel to zoom, R or the button to
// reset, + / - for the point size. summary.html#viewer-only shows the viewer alone, full window.
(function () {
  'use strict';

  var BACKGROUND = [24, 26, 32];  // scripts/check-summary-page.sh expects this colour
  var GREY = [190, 190, 190];     // points of a cloud without colours
  var FOV = 50 * Math.PI / 180;   // across the smaller side of the canvas
  var MAX_PITCH = 1.55;           // just under 90 degrees: the orbit never flips over the pole

  var root = document.getElementById('m3vs-viewer');
  if (!root) return;
  var canvas = root.querySelector('canvas');
  var status = root.querySelector('.m3vs-status');
  var viewerOnly = /(^|[#?&])viewer-only\b/.test(location.hash + location.search);
  if (viewerOnly) document.documentElement.classList.add('m3vs-viewer-only');

  function fail(message) {
    var p = document.createElement('p');
    p.className = 'm3vs-message';
    p.textContent = message;
    root.innerHTML = '';
    root.appendChild(p);
  }

  function decodeBase64(text) {
    var bin = atob(text), n = bin.length, out = new Uint8Array(n);
    for (var i = 0; i < n; ++i) out[i] = bin.charCodeAt(i);
    return out;
  }

  function pack(r, g, b) {  // one ImageData pixel as a little-endian uint32 (RGBA in memory)
    return ((255 << 24) | (b << 16) | (g << 8) | r) >>> 0;
  }

  // Positions are uint16 per axis over the bounding box [min, max]; colours uint8 RGB.
  function decodeCloud(data) {
    var n = data.count;
    var q = decodeBase64(data.positions);
    if (q.length !== 6 * n) throw new Error('positions hold ' + q.length + ' bytes, not 6 x ' + n);
    var rgb = data.colors ? decodeBase64(data.colors) : null;
    if (rgb && rgb.length !== 3 * n) throw new Error('colours hold ' + rgb.length + ' bytes');
    var pos = new Float32Array(3 * n), col = new Uint32Array(n);
    var scale = [0, 1, 2].map(function (k) { return (data.max[k] - data.min[k]) / 65535; });
    var grey = pack(GREY[0], GREY[1], GREY[2]);
    for (var i = 0; i < n; ++i) {
      for (var k = 0; k < 3; ++k) {
        var j = 2 * (3 * i + k);
        pos[3 * i + k] = data.min[k] + (q[j] | (q[j + 1] << 8)) * scale[k];
      }
      col[i] = rgb ? pack(rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]) : grey;
    }
    return {n: n, pos: pos, col: col};
  }

  // The centre and size of the cloud (for the initial target, the near plane and the zoom
  // limits): the box of the 0.5-99.5 % quantiles per axis, so that stray points do not count.
  function robustBounds(cloud) {
    var step = Math.max(1, Math.floor(cloud.n / 20000)), lo = [], hi = [];
    for (var k = 0; k < 3; ++k) {
      var v = [];
      for (var i = 0; i < cloud.n; i += step) v.push(cloud.pos[3 * i + k]);
      v.sort(function (a, b) { return a - b; });
      lo.push(v[Math.floor(0.005 * (v.length - 1))]);
      hi.push(v[Math.ceil(0.995 * (v.length - 1))]);
    }
    var c = [0, 1, 2].map(function (k) { return 0.5 * (lo[k] + hi[k]); });
    var d = [0, 1, 2].map(function (k) { return hi[k] - lo[k]; });
    var r = 0.5 * Math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    return {center: c, radius: r > 0 ? r : 1};  // 1: one point, or all in one place
  }

  function add(a, b, s) { return [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]; }
  function scaled(a, s) { return [s * a[0], s * a[1], s * a[2]]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function cross(a, b) {
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  }
  function normalized(a) { var l = Math.sqrt(dot(a, a)) || 1; return scaled(a, 1 / l); }

  var data = window.M3VS_CLOUD;
  if (!data || typeof data.count !== 'number') {
    fail('The cloud data (viewer/cloud.js) did not load: no 3D view.');
    return;
  }
  if (data.count === 0) {
    fail('The fused cloud has no points: nothing to show.');
    return;
  }
  var cloud, started = performance.now();
  try {
    cloud = decodeCloud(data);
  } catch (e) {
    fail('The cloud data (viewer/cloud.js) is malformed: ' + e.message);
    return;
  }

  // Orbit frame: e1 right, e2 up, e3 from the target towards the eye at yaw = pitch = 0. The
  // writer passes the first camera's rotation (rows: right, down, forward), as in the preview.
  var view = data.view || [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
  var e1 = normalized(view[0]), e2 = normalized(scaled(view[1], -1));
  var e3 = normalized(scaled(view[2], -1));
  var bounds = robustBounds(cloud);
  canvas.setAttribute('data-decode-ms', (performance.now() - started).toFixed(1));
  var cam, pointSize, autoSize;

  function reset() {
    cam = {target: bounds.center.slice(), dist: 1, yaw: 0, pitch: 0};
    fit();
    pointSize = autoSize;
  }

  function quantile(v, q) {
    var sorted = Float64Array.from(v).sort();
    return sorted[Math.round(q * (sorted.length - 1))];
  }

  // Frames the cloud as seen from the initial direction: the target moves sideways to the middle
  // of the points' extent, and the distance is the one at which 99 % of a sample of them lie
  // inside the view (with a margin), so that a few stray points do not shrink the rest.
  function fit() {
    var b = basis(), t = Math.tan(FOV / 2) / Math.min(width, height);
    var tx = t * width, ty = t * height, step = Math.max(1, Math.floor(cloud.n / 20000));
    var xs = [], ys = [], zs = [];
    for (var i = 0; i < cloud.n; i += step) {
      var p = [0, 1, 2].map(function (k) { return cloud.pos[3 * i + k] - cam.target[k]; });
      xs.push(dot(p, b.right)); ys.push(dot(p, b.up)); zs.push(dot(p, b.fwd));
    }
    var sx = 0.5 * (quantile(xs, 0.005) + quantile(xs, 0.995));
    var sy = 0.5 * (quantile(ys, 0.005) + quantile(ys, 0.995));
    cam.target = add(add(cam.target, b.right, sx), b.up, sy);
    var need = xs.map(function (x, j) {  // the distance point j needs; z < 0 is nearer the eye
      return Math.max(Math.abs(x - sx) / tx, Math.abs(ys[j] - sy) / ty, 0.1 * bounds.radius) - zs[j];
    });
    cam.dist = 1.12 * Math.max(quantile(need, 0.99), 0.1 * bounds.radius);
  }

  function basis() {
    var cp = Math.cos(cam.pitch), sp = Math.sin(cam.pitch);
    var back = add(scaled(add(scaled(e1, Math.sin(cam.yaw)), e3, Math.cos(cam.yaw)), cp), e2, sp);
    var fwd = scaled(back, -1);
    var right = normalized(cross(fwd, e2));
    return {eye: add(cam.target, back, cam.dist), fwd: fwd, right: right, up: cross(right, fwd)};
  }

  var width = 0, height = 0, image = null, pixels = null, zbuf = null;

  function resize() {
    var w, h;
    if (viewerOnly) {
      w = window.innerWidth; h = window.innerHeight;
    } else {
      w = Math.min(root.clientWidth || 960, 1280); h = Math.round(0.625 * w);
    }
    w = Math.max(64, Math.floor(w)); h = Math.max(64, Math.floor(h));
    if (w === width && h === height) return;
    width = canvas.width = w; height = canvas.height = h;
    image = ctx.createImageData(w, h);
    pixels = new Uint32Array(image.data.buffer);
    zbuf = new Float32Array(w * h);
  }

  var ctx = canvas.getContext('2d');
  var background = pack(BACKGROUND[0], BACKGROUND[1], BACKGROUND[2]);

  // While the view moves, a frame draws at most this many points (every k-th), so that a big
  // cloud follows the mouse; the full cloud is drawn once it rests.
  var MOVING_POINTS = 150000;

  function render(moving) {
    var t0 = performance.now();
    resize();
    var b = basis(), f = 0.5 * Math.min(width, height) / Math.tan(FOV / 2);
    var cx = 0.5 * width, cy = 0.5 * height, near = 1e-3 * bounds.radius;
    var rx = b.right[0], ry = b.right[1], rz = b.right[2];
    var ux = b.up[0], uy = b.up[1], uz = b.up[2];
    var fx = b.fwd[0], fy = b.fwd[1], fz = b.fwd[2];
    var r0 = dot(b.eye, b.right), u0 = dot(b.eye, b.up), f0 = dot(b.eye, b.fwd);
    var pos = cloud.pos, col = cloud.col, n = cloud.n, w = width, h = height;
    var s = pointSize, half = (s - 1) >> 1, drawn = 0;
    var step = moving ? Math.max(1, Math.ceil(n / MOVING_POINTS)) : 1;
    pixels.fill(background);
    zbuf.fill(Infinity);
    for (var i = 0; i < n; i += step) {
      var x = pos[3 * i], y = pos[3 * i + 1], z = pos[3 * i + 2];
      var zc = x * fx + y * fy + z * fz - f0;
      if (zc < near) continue;
      var px = Math.floor(cx + f * (x * rx + y * ry + z * rz - r0) / zc) - half;
      var py = Math.floor(cy - f * (x * ux + y * uy + z * uz - u0) / zc) - half;
      if (px + s <= 0 || py + s <= 0 || px >= w || py >= h) continue;
      var c = col[i];
      ++drawn;
      for (var yy = Math.max(py, 0), y1 = Math.min(py + s, h); yy < y1; ++yy) {
        for (var xx = Math.max(px, 0), x1 = Math.min(px + s, w); xx < x1; ++xx) {
          var k = yy * w + xx;
          if (zc < zbuf[k]) { zbuf[k] = zc; pixels[k] = c; }
        }
      }
    }
    ctx.putImageData(image, 0, 0);
    // For tests and timing: what the last frame drew, and how long it took.
    canvas.setAttribute('data-drawn', String(drawn));
    canvas.setAttribute('data-render-ms', (performance.now() - t0).toFixed(1));
    if (status) {
      status.textContent = n.toLocaleString('en') + ' points shown' +
          (data.total > n ? ' (of ' + data.total.toLocaleString('en') + ', evenly subsampled)' : '') +
          ', point size ' + s + ' px';
    }
  }

  var pending = false, settle = null;
  function requestRender() {
    if (pending) return;
    pending = true;
    requestAnimationFrame(function () { pending = false; render(cloud.n > MOVING_POINTS); });
    if (cloud.n > MOVING_POINTS) {
      clearTimeout(settle);
      settle = setTimeout(function () { render(false); }, 250);
    }
  }

  // Points big enough that a sparse cloud reads as a surface, one pixel for a dense one.
  resize();
  autoSize = Math.max(1, Math.min(4, Math.round(Math.sqrt(width * height / cloud.n))));
  reset();

  var drag = null;
  canvas.addEventListener('pointerdown', function (e) {
    drag = {x: e.clientX, y: e.clientY, pan: e.button !== 0 || e.shiftKey};
    try { canvas.setPointerCapture(e.pointerId); } catch (err) { /* a synthetic event */ }
    canvas.focus();
    e.preventDefault();
  });
  canvas.addEventListener('pointermove', function (e) {
    if (!drag) return;
    var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX; drag.y = e.clientY;
    if (drag.pan) {
      var b = basis(), k = cam.dist * Math.tan(FOV / 2) / (0.5 * Math.min(width, height));
      cam.target = add(add(cam.target, b.right, -dx * k), b.up, dy * k);
    } else {
      cam.yaw -= 0.008 * dx;
      cam.pitch = Math.max(-MAX_PITCH, Math.min(MAX_PITCH, cam.pitch + 0.008 * dy));
    }
    requestRender();
  });
  function endDrag() { drag = null; }
  canvas.addEventListener('pointerup', endDrag);
  canvas.addEventListener('pointercancel', endDrag);
  canvas.addEventListener('contextmenu', function (e) { e.preventDefault(); });
  canvas.addEventListener('wheel', function (e) {
    var lines = e.deltaMode === 1 ? 33 : e.deltaMode === 2 ? 400 : 1;
    cam.dist *= Math.exp(Math.max(-200, Math.min(200, e.deltaY * lines)) * 0.002);
    cam.dist = Math.max(1e-3 * bounds.radius, Math.min(1e3 * bounds.radius, cam.dist));
    requestRender();
    e.preventDefault();
  }, {passive: false});
  canvas.addEventListener('keydown', function (e) {
    if (e.key === 'r' || e.key === 'R') reset();
    else if (e.key === '+' || e.key === '=') pointSize = Math.min(8, pointSize + 1);
    else if (e.key === '-') pointSize = Math.max(1, pointSize - 1);
    else return;
    requestRender();
    e.preventDefault();
  });
  var button = root.querySelector('.m3vs-reset');
  if (button) button.addEventListener('click', function () { reset(); requestRender(); });
  window.addEventListener('resize', requestRender);

  render(false);  // at once, not on the next frame: a screenshot taken right after load shows it
})();
