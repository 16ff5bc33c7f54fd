(function () {
  var el = document.getElementById('rp-data');
  if (!el) { return; }
  var D = JSON.parse(el.textContent), n = D.t.length, NS = 'http://www.w3.org/2000/svg';
  var slider = document.getElementById('rp-slider'), label = document.getElementById('rp-time');
  var out = document.getElementById('rp-readout'), play = document.getElementById('rp-play');
  var speed = document.getElementById('rp-speed');
  slider.max = String(Math.max(n - 1, 0));
  function mk(parent, tag, attrs) {
    var e = document.createElementNS(NS, tag);
    for (var k in attrs) { e.setAttribute(k, attrs[k]); }
    parent.appendChild(e);
    return e;
  }
  function pts(a) { return a.map(function (p) { return p[0] + ',' + p[1]; }).join(' '); }
  var views = [], cursors = [];
  document.querySelectorAll('div.fig').forEach(function (div) {
    var name = div.getAttribute('data-fig'), svg = div.querySelector('svg');
    if (!svg) { return; }
    if (D.views[name]) {
      var V = D.views[name], cid = 'rp-clip-' + name;
      var cp = mk(svg, 'clipPath', {id: cid});
      mk(cp, 'rect', {x: V.area[0], y: V.area[1], width: V.area[2] - V.area[0], height: V.area[3] - V.area[1]});
      var g = mk(svg, 'g', {'class': 'rp-bodies', 'clip-path': 'url(#' + cid + ')'});
      views.push({V: V, planL: mk(g, 'polyline', {fill: 'none', stroke: '#1f4fd8', 'stroke-width': 2, 'stroke-dasharray': '6 4'}),
        planQ: mk(g, 'polyline', {fill: 'none', stroke: '#d62728', 'stroke-width': 2, 'stroke-dasharray': '6 4'}),
        cable: mk(g, 'line', {stroke: '#333', 'stroke-width': 2}),
        box: mk(g, 'polygon', {fill: 'rgba(214,39,40,0.55)', stroke: '#900', 'stroke-width': 1.5}),
        load: mk(g, 'circle', {r: V.ball, fill: 'rgba(31,79,216,0.8)', stroke: '#123'})});
    }
    if (D.axes[name]) {
      var A = D.axes[name];
      cursors.push({A: A, line: mk(svg, 'line', {'class': 'rp-cursor', y1: A.y0, y2: A.y1, stroke: '#e67e00', 'stroke-width': 2})});
    }
  });
  function f(v, d) { return v.toFixed(d); }
  function show(i) {
    i = Math.max(0, Math.min(n - 1, i | 0));
    slider.value = String(i);
    var t = D.t[i], r = D.rows[i];
    label.textContent = 't = ' + f(t, 2) + ' s';
    views.forEach(function (v) {
      var V = v.V;
      v.load.setAttribute('cx', V.load[i][0]); v.load.setAttribute('cy', V.load[i][1]);
      v.cable.setAttribute('x1', V.load[i][0]); v.cable.setAttribute('y1', V.load[i][1]);
      v.cable.setAttribute('x2', V.quad[i][0]); v.cable.setAttribute('y2', V.quad[i][1]);
      v.box.setAttribute('points', pts(V.hull[i]));
      v.planL.setAttribute('points', pts(V.plan_load[i]));
      v.planQ.setAttribute('points', pts(V.plan_quad[i]));
    });
    cursors.forEach(function (c) {
      var A = c.A, x = A.x0 + (A.x1 - A.x0) * (t - A.t0) / Math.max(A.t1 - A.t0, 1e-9);
      c.line.setAttribute('x1', x); c.line.setAttribute('x2', x);
    });
    // null: not measured; below zero: inside a plate by that depth
    var mm = function (v) {
      return v === null ? '-' : v < 0 ? f(v, 0) + ' mm (inside)' : f(v, 0) + ' mm';
    };
    out.textContent = 'load at (' + f(r[0], 2) + ', ' + f(r[1], 2) + ', ' + f(r[2], 2) + ') m, ' +
      f(r[7], 2) + ' m/s; cable ' + f(r[3], 3) + ' m; roll ' + f(r[4], 1) + ', pitch ' + f(r[5], 1) +
      ', yaw ' + f(r[6], 1) + ' deg | thrust ' + f(r[8], 2) + ' N, moments (' + f(r[9], 3) + ', ' +
      f(r[10], 3) + ', ' + f(r[11], 3) + ') N m, winch ' + f(r[12], 3) + ' N m | clearance: quadrotor ' +
      mm(r[13]) + ', cable ' + mm(r[14]) + ', load ' + mm(r[15]) + ' | planner ' + f(r[16], 2) + ' ms';
  }
  var timer = null, last = 0, pos = 0;
  function tick() {
    if (timer === null) { return; }
    // the clock itself, not the frame's time stamp (which can precede the click)
    var now = performance.now();
    pos += Math.max(0, now - last) / 1000 * parseFloat(speed.value) / D.dt;
    last = now;
    if (pos >= n - 1) { pos = n - 1; show(pos); stop(); return; }
    show(pos);
    timer = setTimeout(tick, 16);
  }
  // a timer rather than animation frames: it also runs where no frame is drawn (a hidden tab,
  // a headless browser)
  function stop() { if (timer !== null) { clearTimeout(timer); } timer = null; play.textContent = 'play'; }
  play.addEventListener('click', function () {
    if (timer !== null) { stop(); return; }
    pos = parseInt(slider.value, 10); if (pos >= n - 1) { pos = 0; }
    play.textContent = 'pause'; last = performance.now(); timer = setTimeout(tick, 16);
  });
  slider.addEventListener('input', function () { stop(); pos = parseInt(slider.value, 10); show(pos); });
  show(0);
  if (location.hash === '#selftest' && views.length) {
    var a = views[0].load.getAttribute('cx') + ',' + views[0].load.getAttribute('cy');
    show((n - 1) / 2);
    var b = views[0].load.getAttribute('cx') + ',' + views[0].load.getAttribute('cy');
    var readout = out.textContent, deepest = 0, least = Infinity;
    // the frame of the smallest clearance of any body: its readout shows a collision's depth
    for (var k = 0; k < n; k++) {
      for (var j = 13; j <= 15; j++) {
        var v = D.rows[k][j];
        if (v !== null && v < least) { least = v; deepest = k; }
      }
    }
    show(deepest);
    document.body.setAttribute('data-selftest', JSON.stringify({frames: n, views: views.length,
      cursors: cursors.length, start: a, middle: b, readout: readout, deepest: out.textContent,
      page_width: document.documentElement.scrollWidth, window_width: window.innerWidth}));
    // and play: from the start, the slider moves on its own
    show(0);
    play.click();
    setTimeout(function () {
      document.body.setAttribute('data-played', slider.value);
    }, 1000);
  }
})();
