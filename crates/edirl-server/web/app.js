// edirl web page: play the proposed maze, submit the walk, watch the learner update its reward estimate.
// Vanilla JS, no build step, no external resources. The server's API is documented in
// crates/edirl-server/src/lib.rs.
'use strict';

(function () {
  // ---------------------------------------------------------------------------------------------------------
  // Constants.

  // Cell colours: the same as the PNG figures (edirl-plot).
  const CELL_COLOUR = { '#': '#404040', o: '#969696', G: '#2ea043', L: '#e8481c', '.': '#ffffff', S: '#ffffff' };
  const GRID_LINE = '#d5d9de';
  // Actions in index order: stay, north, east, south, west (absolute moves).
  const MOVES = [[0, 0], [0, -1], [1, 0], [0, 1], [-1, 0]];
  const ACTION_NAMES = ['stay', 'north', 'east', 'south', 'west'];
  const KEYS = {
    ArrowUp: 1, ArrowRight: 2, ArrowDown: 3, ArrowLeft: 4, Up: 1, Right: 2, Down: 3, Left: 4,
    w: 1, d: 2, s: 3, a: 4, W: 1, D: 2, S: 3, A: 4, ' ': 0, Spacebar: 0, '.': 0,
  };
  const MAX_STEPS = 1000; // the server's limit
  const FRAME = 0.22; // thickness of a maze's outer wall ring, in cells
  const PLAY_COLOUR = '#1f6feb';
  const DEMO_COLOURS = ['#1f6feb', '#9b59b6', '#0e9aa7', '#d6336c', '#8c564b', '#6f42c1', '#2b8a3e'];
  const SIM_COLOUR = '#7b2cbf';
  const POLL_FAST = 500;
  const POLL_SLOW = 4000;
  const REQUEST_TIMEOUT = 30000;
  const STORE_KEY = 'edirl-walk';

  // ---------------------------------------------------------------------------------------------------------
  // State.

  let state = null; // the last GET /api/state
  let play = null; // { env, round, grid, w, h, start, pos, steps: [[s, a], ...], id }
  let pending = null; // a newer proposal, while the person is still walking the previous maze
  let busy = false; // a POST is in flight
  let flash = ''; // a one-off message shown in the status line
  let lastRound = 0;
  let connectionLost = false;
  let pollTimer = null;
  let polling = false;
  let pollAgain = false;
  let historyKey = '';
  let heatKey = '';

  const $ = (id) => document.getElementById(id);

  function el(tag, attrs, ...children) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v === undefined || v === null || v === false) continue;
      if (k === 'class') e.className = v;
      else if (k === 'text') e.textContent = v;
      else if (k === 'style') e.style.cssText = v;
      else e.setAttribute(k, v === true ? '' : String(v));
    }
    for (const c of children) {
      if (c === null || c === undefined || c === false) continue;
      e.append(c instanceof Node ? c : document.createTextNode(String(c)));
    }
    return e;
  }

  const plural = (n, one, many) => `${n} ${n === 1 ? one : many || one + 's'}`;

  // ---------------------------------------------------------------------------------------------------------
  // Maze model (deterministic: blocked moves and moves off the grid stay in place).

  function parseGrid(grid, startState) {
    const h = grid.length;
    const w = Math.max(0, ...grid.map((r) => r.length));
    let start = null;
    for (let y = 0; y < h && start === null; y++) {
      const x = grid[y].indexOf('S');
      if (x >= 0) start = y * w + x;
    }
    if (start === null) start = startState || 0;
    // A ring of walls all round is drawn as a thin frame (`cut` cells of it are cut off on every side).
    let ring = w > 2 && h > 2;
    for (let x = 0; x < w && ring; x++) ring = grid[0][x] === '#' && grid[h - 1][x] === '#';
    for (let y = 0; y < h && ring; y++) ring = grid[y][0] === '#' && grid[y][w - 1] === '#';
    return { grid, w, h, start, cut: ring ? 1 - FRAME : 0 };
  }

  const cellAt = (m, s) => (m.grid[Math.floor(s / m.w)] || '')[s % m.w] || '#';
  const blocks = (c) => c === '#' || c === 'o';

  function step(m, s, a) {
    const x = s % m.w;
    const y = Math.floor(s / m.w);
    const nx = x + MOVES[a][0];
    const ny = y + MOVES[a][1];
    if (nx < 0 || ny < 0 || nx >= m.w || ny >= m.h) return s;
    const n = ny * m.w + nx;
    return blocks(cellAt(m, n)) ? s : n;
  }

  // The big mazes: as large as fits, but leave room for the controls on a laptop screen.
  const SIDE_BY_SIDE = '(min-width: 821px) and (max-height: 820px)'; // as in style.css
  function bigHeight() {
    const side = window.matchMedia && window.matchMedia(SIDE_BY_SIDE).matches;
    return Math.max(220, Math.min(480, (window.innerHeight || 800) - (side ? 250 : 360)));
  }

  const walkStates = (p) => p.steps.map((x) => x[0]).concat([p.pos]);

  // ---------------------------------------------------------------------------------------------------------
  // Canvas drawing.

  // Size `canvas` for maze `m` (plus `extra` cells of width) to fit its container, at most `maxCss` px wide and
  // `maxH` px high. Drawing coordinates stay those of the whole grid (the cut-off wall ring is translated away).
  function fit(canvas, m, maxCss, extra, maxH) {
    extra = extra || 0;
    const w = m.w - 2 * m.cut;
    const h = m.h - 2 * m.cut;
    const wrap = canvas.parentElement;
    const avail = Math.max(120, Math.min(maxCss, (wrap && wrap.clientWidth) || maxCss));
    let cell = Math.max(8, Math.floor(avail / (w + extra)));
    if (maxH) cell = Math.max(8, Math.min(cell, Math.floor(maxH / h)));
    const cssW = Math.round(cell * (w + extra));
    const cssH = Math.round(cell * h);
    const dpr = Math.min(3, window.devicePixelRatio || 1);
    canvas.style.width = cssW + 'px';
    canvas.style.height = cssH + 'px';
    canvas.width = Math.round(cssW * dpr);
    canvas.height = Math.round(cssH * dpr);
    const ctx = canvas.getContext('2d');
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, cssW, cssH);
    ctx.translate(-m.cut * cell, -m.cut * cell);
    canvas.dataset.cell = String(cell);
    return { ctx, cell };
  }

  // Restrict drawing to the visible part of the grid (the rest of the canvas may hold a colour bar).
  function clipGrid(ctx, m, cell) {
    ctx.beginPath();
    ctx.rect(m.cut * cell, m.cut * cell, (m.w - 2 * m.cut) * cell, (m.h - 2 * m.cut) * cell);
    ctx.clip();
  }

  function drawCells(ctx, m, cell) {
    for (let y = 0; y < m.h; y++) {
      for (let x = 0; x < m.w; x++) {
        const c = m.grid[y][x] || '#';
        ctx.fillStyle = CELL_COLOUR[c] || '#ffffff';
        ctx.fillRect(x * cell, y * cell, cell, cell);
      }
    }
    // Grid lines between passable cells.
    ctx.strokeStyle = GRID_LINE;
    ctx.lineWidth = 1;
    for (let y = 0; y < m.h; y++) {
      for (let x = 0; x < m.w; x++) {
        if (m.grid[y][x] === '#') continue;
        ctx.strokeRect(x * cell + 0.5, y * cell + 0.5, cell - 1, cell - 1);
      }
    }
    // The start cell.
    const sx = (m.start % m.w) * cell;
    const sy = Math.floor(m.start / m.w) * cell;
    ctx.fillStyle = '#8a94a0';
    ctx.font = `600 ${Math.max(8, Math.round(cell * 0.28))}px system-ui, sans-serif`;
    ctx.textAlign = 'left';
    ctx.textBaseline = 'top';
    ctx.fillText('S', sx + cell * 0.1, sy + cell * 0.06);
  }

  function centre(m, cell, s, off) {
    return [(s % m.w + 0.5) * cell + (off || 0), (Math.floor(s / m.w) + 0.5) * cell + (off || 0)];
  }

  // A path through cell centres; "stay" steps are drawn as rings.
  function drawPath(ctx, m, cell, states, o) {
    if (!states.length) return;
    ctx.save();
    ctx.globalAlpha = o.alpha || 1;
    ctx.strokeStyle = o.colour;
    ctx.fillStyle = o.colour;
    ctx.lineWidth = o.width || Math.max(2, cell * 0.09);
    ctx.lineJoin = 'round';
    ctx.lineCap = 'round';
    ctx.setLineDash(o.dash ? [cell * 0.18, cell * 0.14] : []);
    ctx.beginPath();
    states.forEach((s, i) => {
      const [x, y] = centre(m, cell, s, o.offset);
      if (i === 0) ctx.moveTo(x, y);
      else ctx.lineTo(x, y);
    });
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.lineWidth = Math.max(1.5, cell * 0.05);
    const stays = new Set();
    for (let i = 1; i < states.length; i++) if (states[i] === states[i - 1]) stays.add(states[i]);
    for (const s of stays) {
      const [x, y] = centre(m, cell, s, o.offset);
      ctx.beginPath();
      ctx.arc(x, y, cell * 0.2, 0, 2 * Math.PI);
      ctx.stroke();
    }
    if (o.endDot) {
      const [x, y] = centre(m, cell, states[states.length - 1], o.offset);
      ctx.beginPath();
      ctx.arc(x, y, Math.max(2.5, cell * 0.12), 0, 2 * Math.PI);
      ctx.fill();
    }
    ctx.restore();
  }

  function drawAgent(ctx, m, cell, s) {
    const [x, y] = centre(m, cell, s);
    ctx.save();
    ctx.beginPath();
    ctx.arc(x, y, cell * 0.3, 0, 2 * Math.PI);
    ctx.fillStyle = PLAY_COLOUR;
    ctx.shadowColor = 'rgba(0,0,0,0.35)';
    ctx.shadowBlur = cell * 0.12;
    ctx.fill();
    ctx.shadowBlur = 0;
    ctx.lineWidth = Math.max(2, cell * 0.06);
    ctx.strokeStyle = '#ffffff';
    ctx.stroke();
    ctx.restore();
  }

  // The paper's heatmap colour: black 0.0 -> red 0.5 -> white 1.0.
  function heatRgb(v) {
    const x = Math.min(1, Math.max(0, v));
    if (x <= 0.5) return [Math.round(510 * x), 0, 0];
    const gb = Math.round(510 * (x - 0.5));
    return [255, gb, gb];
  }
  const rgb = (c) => `rgb(${c[0]},${c[1]},${c[2]})`;
  const contrast = (c) => (0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2] > 140 ? '#000000' : '#ffffff');

  // The scaled posterior mean over the base maze, with values in the cells and a colour bar.
  function drawHeatmap(canvas, base, scaled, maxCss, maxH) {
    const bar = true;
    const { ctx, cell } = fit(canvas, base, maxCss, bar ? 1.6 : 0, maxH);
    const fontPx = Math.max(7, Math.round(cell * 0.34));
    ctx.save();
    clipGrid(ctx, base, cell);
    ctx.textAlign = 'center';
    ctx.textBaseline = 'middle';
    for (let y = 0; y < base.h; y++) {
      for (let x = 0; x < base.w; x++) {
        const s = y * base.w + x;
        const c = base.grid[y][x] || '#';
        const v = scaled ? scaled[s] : null;
        if (c === '#' || v === null || v === undefined) {
          ctx.fillStyle = c === '#' ? CELL_COLOUR['#'] : '#c8ccd1';
          ctx.fillRect(x * cell, y * cell, cell, cell);
          continue;
        }
        const col = heatRgb(v);
        ctx.fillStyle = rgb(col);
        ctx.fillRect(x * cell, y * cell, cell, cell);
        // Goals and lava of the base maze: a small corner mark.
        if (c === 'G' || c === 'L') {
          const t = Math.max(4, cell * 0.26);
          ctx.beginPath();
          ctx.moveTo(x * cell, y * cell);
          ctx.lineTo(x * cell + t, y * cell);
          ctx.lineTo(x * cell, y * cell + t);
          ctx.closePath();
          ctx.fillStyle = CELL_COLOUR[c];
          ctx.fill();
        }
        ctx.fillStyle = contrast(col);
        ctx.font = `${fontPx}px system-ui, sans-serif`;
        ctx.fillText(v.toFixed(1), (x + 0.5) * cell, (y + 0.52) * cell);
      }
    }
    ctx.strokeStyle = 'rgba(128,128,128,0.35)';
    ctx.lineWidth = 1;
    for (let y = 0; y < base.h; y++) {
      for (let x = 0; x < base.w; x++) {
        if (base.grid[y][x] !== '#') ctx.strokeRect(x * cell + 0.5, y * cell + 0.5, cell - 1, cell - 1);
      }
    }
    ctx.restore();
    if (bar) {
      const x0 = (base.w - base.cut) * cell + cell * 0.2;
      const bw = Math.max(6, cell * 0.3);
      const y0 = (base.cut + 0.45) * cell;
      const y1 = (base.h - base.cut - 0.45) * cell;
      for (let y = Math.floor(y0); y < y1; y++) {
        ctx.fillStyle = rgb(heatRgb(1 - (y - y0) / (y1 - y0)));
        ctx.fillRect(x0, y, bw, 1);
      }
      ctx.strokeStyle = '#888';
      ctx.strokeRect(x0 + 0.5, y0 + 0.5, bw - 1, y1 - y0 - 1);
      ctx.fillStyle = '#333';
      ctx.font = `${Math.max(8, Math.round(cell * 0.3))}px system-ui, sans-serif`;
      ctx.textAlign = 'left';
      ctx.textBaseline = 'middle';
      [[y0, '1.0'], [(y0 + y1) / 2, '0.5'], [y1, '0.0']].forEach(([y, t]) => ctx.fillText(t, x0 + bw + 3, y));
    }
  }

  // ---------------------------------------------------------------------------------------------------------
  // Talking to the server.

  async function api(method, path, body) {
    const opt = { method, headers: { accept: 'application/json' }, cache: 'no-store' };
    if (body !== undefined) {
      opt.headers['content-type'] = 'application/json';
      opt.body = JSON.stringify(body);
    }
    const ctl = typeof AbortController === 'function' ? new AbortController() : null;
    if (ctl) opt.signal = ctl.signal;
    const timer = setTimeout(() => ctl && ctl.abort(), REQUEST_TIMEOUT);
    let res;
    let text;
    try {
      res = await fetch(path, opt);
      text = await res.text();
    } catch (e) {
      throw new Error(`cannot reach the server (${e && e.name === 'AbortError' ? 'timed out' : e.message || e})`);
    } finally {
      clearTimeout(timer);
    }
    let data = null;
    try {
      data = text ? JSON.parse(text) : null;
    } catch (_) {
      data = null;
    }
    if (!res.ok) {
      const msg = data && typeof data.error === 'string' ? data.error : `${res.status} ${res.statusText}`.trim();
      const err = new Error(msg);
      err.status = res.status;
      throw err;
    }
    return data;
  }

  function showError(msg) {
    $('error-text').textContent = msg;
    $('error').hidden = false;
  }

  function clearError() {
    $('error').hidden = true;
    $('error-text').textContent = '';
  }

  function schedule(ms) {
    clearTimeout(pollTimer);
    pollTimer = setTimeout(refresh, ms);
  }

  function pollDelay() {
    if (connectionLost) return 2000;
    if (!state) return POLL_FAST;
    const j = state.job || {};
    if (j.state === 'running' || (!state.proposal && j.state !== 'failed')) return POLL_FAST;
    if (document.hidden) return 15000;
    return POLL_SLOW;
  }

  async function refresh() {
    if (polling) {
      pollAgain = true;
      return;
    }
    polling = true;
    try {
      const s = await api('GET', '/api/state');
      if (connectionLost) {
        connectionLost = false;
        clearError();
      }
      apply(s);
    } catch (e) {
      if (!connectionLost) showError(`Lost contact with the server: ${e.message}. Retrying…`);
      connectionLost = true;
    } finally {
      polling = false;
      if (pollAgain) {
        pollAgain = false;
        schedule(0);
      } else {
        schedule(pollDelay());
      }
    }
  }

  function newId() {
    const b = new Uint8Array(9);
    if (window.crypto && window.crypto.getRandomValues) window.crypto.getRandomValues(b);
    else for (let i = 0; i < b.length; i++) b[i] = Math.floor(Math.random() * 256);
    return 'web-' + Date.now().toString(36) + '-' + Array.from(b, (x) => x.toString(16).padStart(2, '0')).join('');
  }

  // ---------------------------------------------------------------------------------------------------------
  // The walk.

  function save() {
    try {
      if (play && play.steps.length) {
        localStorage.setItem(STORE_KEY, JSON.stringify({ env: play.env, steps: play.steps, id: play.id }));
      } else {
        localStorage.removeItem(STORE_KEY);
      }
    } catch (_) {
      /* storage may be unavailable */
    }
  }

  // Restore an unsubmitted walk after a reload, if it is still valid in this maze.
  function restore(p) {
    try {
      const saved = JSON.parse(localStorage.getItem(STORE_KEY) || 'null');
      if (!saved || saved.env !== p.env || !Array.isArray(saved.steps)) return;
      let pos = p.start;
      for (const st of saved.steps) {
        if (!Array.isArray(st) || st[0] !== pos || !(st[1] >= 0 && st[1] < MOVES.length)) return;
        pos = step(p, pos, st[1]);
      }
      p.steps = saved.steps.slice(0, MAX_STEPS);
      p.pos = pos;
      p.id = typeof saved.id === 'string' ? saved.id : null;
    } catch (_) {
      /* ignore */
    }
  }

  function loadPlay(proposal) {
    const m = parseGrid(proposal.maze, state && state.start_state);
    play = Object.assign(m, { env: proposal.env, round: proposal.round, pos: m.start, steps: [], id: null });
    restore(play);
    pending = null;
    const c = $('maze');
    c.classList.remove('fresh');
    void c.offsetWidth; // restart the animation
    c.classList.add('fresh');
  }

  function changed() {
    play.id = null; // a different walk: a different demonstration id
    flash = '';
    save();
    renderPlay();
  }

  function move(a) {
    if (!play || busy) return;
    if (play.steps.length >= MAX_STEPS) {
      showError(`A demonstration can have at most ${MAX_STEPS} steps: submit or undo.`);
      return;
    }
    const from = play.pos;
    const to = step(play, from, a);
    play.steps.push([from, a]);
    play.pos = to;
    if (a !== 0 && to === from) bump();
    changed();
  }

  function undo() {
    if (!play || busy || !play.steps.length) return;
    play.pos = play.steps.pop()[0];
    changed();
  }

  function restart() {
    if (!play || busy || !play.steps.length) return;
    play.steps = [];
    play.pos = play.start;
    changed();
  }

  function bump() {
    const c = $('maze');
    c.classList.remove('bump');
    void c.offsetWidth;
    c.classList.add('bump');
  }

  async function submit() {
    if (!play || busy) return;
    if (!play.steps.length) {
      flash = 'Walk at least one step (or press "stay") before submitting.';
      renderStatus();
      return;
    }
    if (!play.id) play.id = newId();
    save();
    busy = true;
    renderPlay();
    const n = play.steps.length;
    const sent = play;
    try {
      const r = await api('POST', '/api/demonstrations', { id: play.id, env: play.env, steps: play.steps, end: play.pos });
      clearError();
      flash = r.duplicate
        ? `That demonstration was already recorded (round ${r.round}).`
        : `Recorded your ${n}-step demonstration (round ${r.round}).`;
      if (play === sent) {
        play.steps = [];
        play.pos = play.start;
        play.id = null;
        save();
      }
      if (state && r.job) state.job = r.job;
      if (pending) {
        loadPlay(pending);
      }
    } catch (e) {
      showError(`Could not submit the demonstration: ${e.message}`);
    } finally {
      busy = false;
      render();
      schedule(100);
    }
  }

  async function simulate() {
    if (busy) return;
    busy = true;
    renderPlay();
    try {
      const r = await api('POST', '/api/simulate', {});
      clearError();
      flash = r.duplicate
        ? `The simulated expert's demonstration was already recorded (round ${r.round}).`
        : `The simulated expert demonstrated in round ${r.round}: its path is in the history (dashed).`;
      if (state && r.job) state.job = r.job;
    } catch (e) {
      showError(`Could not ask the simulated expert: ${e.message}`);
    } finally {
      busy = false;
      render();
      schedule(100);
    }
  }

  async function repropose() {
    try {
      const j = await api('POST', '/api/propose', {});
      clearError();
      if (state && j) state.job = j;
      flash = '';
    } catch (e) {
      showError(`Could not restart inference and design: ${e.message}`);
    }
    render();
    schedule(100);
  }

  // ---------------------------------------------------------------------------------------------------------
  // Applying and rendering the server's state.

  function apply(s) {
    state = s;
    if (s.kind !== 'maze') {
      showError('This session is not a maze: the web page only plays mazes (use the `edirl session` commands).');
    }
    const p = s.proposal;
    if (p && p.maze) {
      if (!play) {
        loadPlay(p);
      } else if (p.env === play.env) {
        play.round = p.round;
        pending = null;
      } else if (!play.steps.length || busy) {
        loadPlay(p);
      } else {
        pending = p;
      }
      if (p.round > lastRound) {
        if (lastRound > 0 && !pending) flash = `The estimate is updated. Round ${p.round}: here is the learner's next maze.`;
        lastRound = p.round;
      }
    }
    render();
  }

  function render() {
    renderHeader();
    renderStatus();
    renderPlay();
    renderHeat();
    renderHistory();
  }

  function renderHeader() {
    const r = $('round');
    if (!state) return;
    const p = state.proposal;
    const shown = play ? play.round : p ? p.round : 0;
    r.textContent = shown
      ? `Round ${shown} · ${plural(state.n_demos, 'demonstration')} so far`
      : `No proposal yet · ${plural(state.n_demos, 'demonstration')}`;
    r.dataset.round = String(shown);
    const sim = $('simulate');
    sim.hidden = !state.can_simulate;
  }

  function renderStatus() {
    const box = $('status');
    const text = $('status-text');
    const prog = $('progress');
    const bar = $('progress-bar');
    const retry = $('retry');
    if (!state) return;
    const j = state.job || { state: 'idle', message: '', progress: 0 };
    let kind = 'idle';
    let msg = '';
    let showProgress = false;
    let pct = 0;
    retry.hidden = true;
    if (j.state === 'running') {
      kind = 'running';
      showProgress = true;
      pct = Math.round(100 * Math.min(1, Math.max(0, j.progress || 0)));
      const sampling = state.n_demos > 0 && pct < 100;
      msg = sampling
        ? `Updating the reward estimate (MCMC ${pct}%), then designing the next maze…`
        : state.n_demos > 0
          ? 'Designing the next maze…'
          : 'The learner is designing its first maze…';
      prog.classList.toggle('indeterminate', !sampling);
    } else if (j.state === 'failed') {
      kind = 'failed';
      msg = `Inference and design failed: ${j.message || 'unknown error'}`;
      retry.hidden = false;
      retry.textContent = 'Try again';
    } else if (!state.proposal) {
      kind = 'waiting';
      msg = 'Waiting for the learner to propose a maze…';
      retry.hidden = false;
      retry.textContent = 'Start';
    } else if (state.stale) {
      kind = 'waiting';
      msg = 'New demonstrations are waiting for an update…';
      retry.hidden = false;
      retry.textContent = 'Update now';
    } else {
      kind = 'idle';
      msg = play && play.steps.length
        ? 'Press Submit (Enter) when your walk shows what you want.'
        : 'Show the learner what you want: walk the maze, then submit.';
    }
    box.dataset.state = kind;
    text.textContent = flash ? `${flash} ${msg}` : msg;
    prog.hidden = !showProgress;
    prog.setAttribute('aria-valuenow', String(pct));
    const width = (prog.classList.contains('indeterminate') ? 100 : pct) + '%';
    if (!showProgress || prog.dataset.mode !== String(prog.classList.contains('indeterminate'))) {
      // No sliding animation when the bar (re)appears or changes mode, only while it fills.
      bar.style.transition = 'none';
      bar.style.width = width;
      void bar.offsetWidth;
      bar.style.transition = '';
      prog.dataset.mode = String(prog.classList.contains('indeterminate'));
    } else {
      bar.style.width = width;
    }
    if (!showProgress) prog.dataset.mode = '';
    const nm = $('newmaze');
    if (pending) {
      $('newmaze-text').textContent =
        `The learner proposed a new maze (round ${pending.round}). Finish and submit this walk, or switch now (this walk is dropped).`;
      nm.hidden = false;
    } else {
      nm.hidden = true;
    }
  }

  function renderPlay() {
    const c = $('maze');
    const has = !!play;
    for (const b of document.querySelectorAll('.move')) b.disabled = !has || busy;
    $('undo').disabled = !has || busy || !play.steps.length;
    $('restart').disabled = !has || busy || !play.steps.length;
    $('submit').disabled = !has || busy || !play.steps.length;
    $('simulate').disabled = busy || !(state && state.proposal);
    $('submit').textContent = busy ? 'Sending…' : 'Submit';
    if (!has) {
      $('steps').textContent = '0';
      return;
    }
    const n = play.steps.length;
    $('steps').textContent = String(n);
    $('steps-label').textContent = n === 1 ? 'step' : 'steps';
    const here = cellAt(play, play.pos);
    const x = play.pos % play.w;
    const y = Math.floor(play.pos / play.w);
    $('where').textContent = here === 'G' ? `on a goal (${x}, ${y})` : here === 'L' ? `in lava (${x}, ${y})` : `at (${x}, ${y})`;
    $('where').className = 'where' + (here === 'G' ? ' goal' : here === 'L' ? ' lava' : '');
    c.dataset.env = play.env;
    c.dataset.round = String(play.round);
    c.dataset.pos = String(play.pos);
    c.dataset.steps = String(n);
    c.setAttribute('aria-label', `round ${play.round} maze: you are ${$('where').textContent} after ${plural(n, 'step')}`);
    $('play-title').textContent = `Round ${play.round}: walk the maze the way you want`;
    const { ctx, cell } = fit(c, play, 480, 0, bigHeight());
    drawCells(ctx, play, cell);
    // This round's recorded demonstrations, faintly, for comparison.
    const round = state && state.history ? state.history.find((r) => r.round === play.round && r.env === play.env) : null;
    if (round) {
      round.demonstrations.forEach((d, i) => {
        drawPath(ctx, play, cell, d.states, {
          colour: d.source === 'simulated' ? SIM_COLOUR : '#5b6b7f',
          alpha: 0.3,
          width: Math.max(2, cell * 0.06),
          dash: d.source === 'simulated',
          offset: ((i % 5) - 2) * cell * 0.05,
        });
      });
    }
    drawPath(ctx, play, cell, walkStates(play), { colour: PLAY_COLOUR, alpha: 0.85 });
    drawAgent(ctx, play, cell, play.pos);
  }

  function baseMaze() {
    if (!state || !state.base) return null;
    return parseGrid(state.base.grid, state.start_state);
  }

  function renderHeat() {
    if (!state) return;
    const base = baseMaze();
    if (!base) return;
    const post = state.posterior;
    const p = state.proposal;
    const cap = $('estimate-caption');
    const meta = $('estimate-meta');
    const key = JSON.stringify([post && post.scaled_mean, $('heatmap').parentElement.clientWidth, window.innerHeight, state.stale, state.n_demos]);
    if (key === heatKey) return;
    heatKey = key;
    const c = $('heatmap');
    if (post && post.scaled_mean) {
      drawHeatmap(c, base, post.scaled_mean, 480 * 1.18, bigHeight());
      c.dataset.ready = 'true';
      const n = p ? p.n_demos : state.n_demos;
      cap.textContent = `The learner's estimate of your reward after ${plural(n, 'demonstration')} (posterior mean, scaled to [0, 1]).`
        + (state.stale ? ' Updating with your new demonstrations…' : '');
      const bits = [`${post.n_samples} samples`, `acceptance ${post.acceptance.toFixed(2)}`];
      if (post.rhat_max !== null && post.rhat_max !== undefined) bits.push(`max R̂ ${post.rhat_max.toFixed(3)}`);
      if (post.ess_min !== null && post.ess_min !== undefined) bits.push(`min ESS ${Math.round(post.ess_min)}`);
      meta.textContent = bits.join(' · ');
      const t = Date.now();
      $('fig-mean').href = `/api/figures/posterior-mean.png?t=${t}`;
      $('fig-sd').href = `/api/figures/posterior-sd.png?t=${t}`;
    } else {
      // No estimate yet: the base maze, faded.
      const { ctx, cell } = fit(c, base, 480 * 1.18, 1.6, bigHeight());
      clipGrid(ctx, base, cell);
      drawCells(ctx, base, cell);
      ctx.fillStyle = 'rgba(255,255,255,0.6)';
      ctx.fillRect(0, 0, base.w * cell, base.h * cell);
      ctx.fillStyle = '#555';
      ctx.textAlign = 'center';
      ctx.textBaseline = 'middle';
      ctx.font = `${Math.max(12, Math.round(cell * 0.45))}px system-ui, sans-serif`;
      ctx.fillText(state.n_demos ? 'updating…' : 'no estimate yet', (base.w * cell) / 2, (base.h * cell) / 2);
      c.dataset.ready = 'false';
      cap.textContent = state.n_demos
        ? 'Computing the first estimate from your demonstrations…'
        : 'No demonstrations yet: the learner only has its prior. Your first walk gives it its first estimate.';
      meta.textContent = '';
    }
    $('fig-proposal').href = `/api/figures/proposal.png?t=${Date.now()}`;
  }

  function renderHistory() {
    if (!state) return;
    const box = $('history');
    const key = JSON.stringify([state.history, box.clientWidth]);
    if (key === historyKey) return;
    historyKey = key;
    box.textContent = '';
    const rounds = (state.history || []).slice().sort((a, b) => b.round - a.round);
    if (!rounds.length) {
      box.append(el('p', { class: 'hint', text: 'No rounds yet.' }));
      return;
    }
    const base = baseMaze();
    const current = state.proposal ? state.proposal.round : null;
    for (const r of rounds) {
      const item = el('article', { class: 'round-item', id: `history-round-${r.round}`, 'data-round': r.round });
      const nd = r.demonstrations.length;
      item.append(
        el('header', {},
          el('h3', { text: `Round ${r.round}` }),
          r.round === current ? el('span', { class: 'tag', text: 'current' }) : null,
          el('span', {
            class: 'meta',
            text: `${plural(nd, 'demonstration')}` + (r.regret !== null && r.regret !== undefined ? ` · Bayesian regret ${r.regret.toFixed(3)}` : ''),
          })),
      );
      const body = el('div', { class: 'round-body' });
      const mazeFig = el('figure', {});
      const mc = el('canvas', { class: 'hist-maze', 'aria-label': `round ${r.round}: maze and demonstrations`, role: 'img' });
      mazeFig.append(el('div', { class: 'canvas-box' }, mc), el('figcaption', { text: 'the maze, with its demonstrations' }));
      const heatFig = el('figure', {});
      const hc = el('canvas', { class: 'hist-heat', 'aria-label': `estimate after round ${r.round}`, role: 'img' });
      heatFig.append(el('div', { class: 'canvas-box' }, hc), el('figcaption', { text: `estimate after round ${r.round}` }));
      body.append(mazeFig, heatFig);
      item.append(body);
      const list = el('ul', { class: 'demos' });
      let human = 0;
      r.demonstrations.forEach((d) => {
        const sim = d.source === 'simulated';
        const colour = sim ? SIM_COLOUR : DEMO_COLOURS[human++ % DEMO_COLOURS.length];
        d._colour = colour;
        const who = sim ? 'simulated expert' : d.source === 'file' ? 'from a file' : 'you';
        const last = d.states[d.states.length - 1];
        const m = r.maze ? parseGrid(r.maze, state.start_state) : null;
        const endCell = m ? cellAt(m, last) : '';
        const ends = endCell === 'G' ? ' · ends on a goal' : endCell === 'L' ? ' · ends in lava' : '';
        list.append(el('li', { 'data-id': d.id, 'data-source': d.source },
          el('i', { class: 'line' + (sim ? ' dashed' : ''), style: `border-color:${colour}` }),
          `${who} · ${plural(d.actions.length, 'step')}${ends}`));
      });
      if (!nd) list.append(el('li', { class: 'hint', text: 'no demonstrations in this maze yet' }));
      item.append(list);
      item.append(el('details', {}, el('summary', { text: 'environment id' }), el('code', { text: r.env })));
      box.append(item);
      // Draw after insertion, so the canvases know their container's width.
      if (r.maze) {
        const m = parseGrid(r.maze, state.start_state);
        const { ctx, cell } = fit(mc, m, 230);
        drawCells(ctx, m, cell);
        r.demonstrations.forEach((d, i) => {
          drawPath(ctx, m, cell, d.states, {
            colour: d._colour,
            alpha: 0.9,
            width: Math.max(2, cell * 0.08),
            dash: d.source === 'simulated',
            offset: nd > 1 ? ((i % 5) - (Math.min(nd, 5) - 1) / 2) * cell * 0.08 : 0,
            endDot: true,
          });
        });
      }
      if (r.estimate && r.estimate.scaled_mean && base) {
        drawHeatmap(hc, base, r.estimate.scaled_mean, 230 * 1.18);
      } else {
        hc.replaceWith(el('div', {
          class: 'pending-estimate',
          text: nd ? (state.job && state.job.state === 'running' ? 'computing…' : 'pending') : 'once someone demonstrates in this maze',
        }));
      }
    }
  }

  // ---------------------------------------------------------------------------------------------------------
  // Input: keyboard, buttons, touch.

  const PLAY_BUTTONS = new Set(['undo', 'restart', 'submit']);

  function onKey(e) {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const t = e.target;
    if (t && t !== document.body) {
      const tag = t.tagName;
      const textual = tag === 'TEXTAREA' || tag === 'SELECT' || t.isContentEditable
        || (tag === 'INPUT' && !/^(checkbox|radio|button|submit|range)$/i.test(t.type || ''));
      if (textual) return;
      // Enter/Space on other focused controls (links, "Try again", "dismiss", details) keep their meaning.
      const control = tag === 'A' || tag === 'SUMMARY' || (tag === 'BUTTON' && !t.classList.contains('move') && !PLAY_BUTTONS.has(t.id));
      if (control && (e.key === 'Enter' || e.key === ' ' || e.key === 'Spacebar')) return;
    }
    const k = e.key;
    if (Object.prototype.hasOwnProperty.call(KEYS, k)) {
      e.preventDefault();
      move(KEYS[k]);
    } else if (k === 'Backspace') {
      e.preventDefault();
      undo();
    } else if ((k === 'r' || k === 'R') && !e.repeat) {
      e.preventDefault();
      restart();
    } else if (k === 'Enter' && !e.repeat) {
      e.preventDefault();
      submit();
    }
  }

  function onKeyUp(e) {
    // Space activates a focused button on key-up: we already handled it on key-down.
    if ((e.key === ' ' || e.key === 'Spacebar') && e.target && e.target.tagName === 'BUTTON'
      && (e.target.classList.contains('move') || PLAY_BUTTONS.has(e.target.id))) {
      e.preventDefault();
    }
  }

  function setupTouch() {
    const c = $('maze');
    let start = null;
    c.addEventListener('pointerdown', (e) => {
      start = { x: e.clientX, y: e.clientY, id: e.pointerId };
      if (c.setPointerCapture) {
        try {
          c.setPointerCapture(e.pointerId);
        } catch (_) {
          /* ignore */
        }
      }
      e.preventDefault();
    });
    c.addEventListener('pointercancel', () => {
      start = null;
    });
    c.addEventListener('pointerup', (e) => {
      if (!start || start.id !== e.pointerId || !play) return;
      const dx = e.clientX - start.x;
      const dy = e.clientY - start.y;
      start = null;
      const swipe = Math.max(24, (Number(c.dataset.cell) || 40) * 0.5);
      if (Math.abs(dx) >= swipe || Math.abs(dy) >= swipe) {
        move(Math.abs(dx) > Math.abs(dy) ? (dx > 0 ? 2 : 4) : dy > 0 ? 3 : 1);
        return;
      }
      // A tap: one step towards the tapped cell (on the agent: stay).
      const rect = c.getBoundingClientRect();
      const cell = rect.width / (play.w - 2 * play.cut);
      const tx = Math.floor((e.clientX - rect.left) / cell + play.cut);
      const ty = Math.floor((e.clientY - rect.top) / cell + play.cut);
      const ax = play.pos % play.w;
      const ay = Math.floor(play.pos / play.w);
      const ddx = tx - ax;
      const ddy = ty - ay;
      if (!ddx && !ddy) move(0);
      else if (Math.abs(ddx) >= Math.abs(ddy)) move(ddx > 0 ? 2 : 4);
      else move(ddy > 0 ? 3 : 1);
    });
  }

  function setup() {
    document.addEventListener('keydown', onKey);
    document.addEventListener('keyup', onKeyUp);
    for (const b of document.querySelectorAll('.move')) {
      b.addEventListener('click', () => move(Number(b.dataset.action)));
      // Keep keyboard focus where it was (no focus ring on tap/click).
      b.addEventListener('mousedown', (e) => e.preventDefault());
    }
    for (const id of ['undo', 'restart', 'submit', 'simulate']) {
      $(id).addEventListener('mousedown', (e) => e.preventDefault());
    }
    $('undo').addEventListener('click', undo);
    $('restart').addEventListener('click', restart);
    $('submit').addEventListener('click', submit);
    $('simulate').addEventListener('click', simulate);
    $('retry').addEventListener('click', repropose);
    $('error-close').addEventListener('click', clearError);
    $('newmaze-play').addEventListener('click', () => {
      if (pending) {
        loadPlay(pending);
        save();
        render();
      }
    });
    setupTouch();
    if (window.innerWidth < 600 && $('about')) $('about').open = false;
    let resizeTimer = null;
    window.addEventListener('resize', () => {
      clearTimeout(resizeTimer);
      resizeTimer = setTimeout(() => {
        heatKey = '';
        historyKey = '';
        render();
      }, 120);
    });
    document.addEventListener('visibilitychange', () => {
      if (!document.hidden) schedule(0);
    });
    try {
      window.focus();
    } catch (_) {
      /* ignore */
    }
    refresh();
  }

  // For tests and debugging: read-only views of the page's state.
  window.edirl = {
    get state() {
      return state;
    },
    get play() {
      return play && {
        env: play.env, round: play.round, grid: play.grid, w: play.w, h: play.h, start: play.start, pos: play.pos,
        steps: play.steps.slice(),
      };
    },
    actions: ACTION_NAMES,
  };

  if (document.readyState === 'loading') document.addEventListener('DOMContentLoaded', setup);
  else setup();
})();
