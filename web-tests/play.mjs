// Headless-browser test of the edirl web page: a real `edirl serve`, a real Chromium, real key presses; the
// page under its Content-Security-Policy (no violations), and another site's page (a form, no-cors and CORS
// fetches, a frame) and a DNS-rebinding host name that must all fail to reach the server.
//
//   cd web-tests && npm ci && node play.mjs
//
// Environment: EDIRL_BIN (default ../target/release/edirl), CHROMIUM (default /usr/bin/chromium),
// WEB_SHOT (default ../docs/figures/web.png), KEEP_SESSION=1 keeps the temporary session folder.
// Prints `web: 1 passed, 0 failed` on success, `web: 0 passed, 1 failed` (and why) on failure.

import { chromium } from 'playwright-core';
import { spawn, spawnSync } from 'node:child_process';
import fs from 'node:fs';
import http from 'node:http';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const BIN = process.env.EDIRL_BIN ? path.resolve(process.env.EDIRL_BIN) : path.resolve(here, '../target/release/edirl');
const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
const SHOT = process.env.WEB_SHOT ? path.resolve(process.env.WEB_SHOT) : path.resolve(here, '../docs/figures/web.png');
const WAIT = 60_000; // every single wait
const OVERALL = 300_000; // the whole test
const KEY_OF = { 0: ' ', 1: 'ArrowUp', 2: 'ArrowRight', 3: 'ArrowDown', 4: 'ArrowLeft' };
const MOVES = [[0, 0], [0, -1], [1, 0], [0, 1], [-1, 0]];

const t0 = Date.now();
let server = null;
let serverLog = '';
let browser = null;
let evilServer = null;
let tmp = null;
let finished = false;

const log = (m) => console.log(`[${((Date.now() - t0) / 1000).toFixed(1)}s] ${m}`);

class TestFailure extends Error {}
function check(cond, msg) {
  if (!cond) throw new TestFailure(msg);
}

function killServer() {
  if (evilServer) evilServer.close();
  if (server && server.exitCode === null && server.signalCode === null) {
    try {
      server.kill('SIGKILL');
    } catch (_) {
      /* already gone */
    }
  }
}
// Whatever happens, never leave the server running.
process.on('exit', killServer);
for (const sig of ['SIGINT', 'SIGTERM', 'SIGHUP']) {
  process.on(sig, () => {
    killServer();
    console.log(`web: 0 passed, 1 failed (interrupted by ${sig})`);
    process.exit(1);
  });
}

async function freePort() {
  return new Promise((resolve, reject) => {
    const s = net.createServer();
    s.unref();
    s.on('error', reject);
    s.listen(0, '127.0.0.1', () => {
      const { port } = s.address();
      s.close(() => resolve(port));
    });
  });
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function getJson(url, init) {
  const res = await fetch(url, { ...init, signal: AbortSignal.timeout(10_000) });
  const text = await res.text();
  let body = null;
  try {
    body = JSON.parse(text);
  } catch (_) {
    body = text;
  }
  return { status: res.status, body };
}

// Poll `fn` (async, returns a truthy value when done) every `every` ms, at most `ms` ms.
async function until(what, fn, ms = WAIT, every = 200) {
  const end = Date.now() + ms;
  let last = null;
  while (Date.now() < end) {
    try {
      const v = await fn();
      if (v) return v;
    } catch (e) {
      last = e;
    }
    if (server && server.exitCode !== null) throw new TestFailure(`the server exited (${server.exitCode}) while waiting for ${what}:\n${serverLog}`);
    await sleep(every);
  }
  throw new TestFailure(`timed out after ${ms / 1000} s waiting for ${what}${last ? ` (last error: ${last.message})` : ''}`);
}

// Shortest path (actions) from `start` to the nearest goal over the grid, moving as the server does.
// Avoids lava when it can (`avoid`), as a person would.
function pathToGoal(grid, start, avoid = 'L') {
  return bfs(grid, start, avoid) || bfs(grid, start, '');
}

function bfs(grid, start, avoid) {
  const h = grid.length;
  const w = Math.max(...grid.map((r) => r.length));
  const cell = (s) => grid[Math.floor(s / w)][s % w];
  const prev = new Map([[start, null]]);
  const queue = [start];
  while (queue.length) {
    const s = queue.shift();
    if (cell(s) === 'G') {
      const actions = [];
      for (let c = s; prev.get(c); c = prev.get(c)[0]) actions.unshift(prev.get(c)[1]);
      return { actions, goal: s };
    }
    for (let a = 1; a <= 4; a++) {
      const x = (s % w) + MOVES[a][0];
      const y = Math.floor(s / w) + MOVES[a][1];
      if (x < 0 || y < 0 || x >= w || y >= h) continue;
      const n = y * w + x;
      if (grid[y][x] === '#' || grid[y][x] === 'o' || avoid.includes(grid[y][x]) || prev.has(n)) continue;
      prev.set(n, [s, a]);
      queue.push(n);
    }
  }
  return null;
}

async function main() {
  check(fs.existsSync(BIN), `no edirl binary at ${BIN} (build it: cargo build --release -p edirl-cli, or set EDIRL_BIN)`);
  check(fs.existsSync(CHROMIUM), `no Chromium at ${CHROMIUM} (apt-get install -y chromium, or set CHROMIUM)`);

  // A small, fast session.
  tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'edirl-web-'));
  const settings = path.join(tmp, 'settings.json');
  fs.writeFileSync(settings, JSON.stringify({
    birl: { beta: 20, burn_in: 2000, steps: 2000, thin: 2, chains: 2 },
    design_samples: 100,
    candidates: 20,
  }));
  const dir = path.join(tmp, 'session');
  const made = spawnSync(BIN, ['session', 'new', dir, '--maze', 'original', '--config', settings], { encoding: 'utf8', timeout: WAIT });
  check(made.status === 0, `edirl session new failed (${made.status ?? made.signal ?? made.error}):\n${made.stdout}${made.stderr}`);
  log(`session in ${dir}`);

  const port = await freePort();
  const base = `http://127.0.0.1:${port}`;
  server = spawn(BIN, ['serve', dir, '--bind', `127.0.0.1:${port}`], { stdio: ['ignore', 'pipe', 'pipe'] });
  server.stdout.on('data', (d) => { serverLog += d; });
  server.stderr.on('data', (d) => { serverLog += d; });
  server.on('error', (e) => { serverLog += `spawn error: ${e.message}\n`; });
  await until('the server to answer', async () => (await getJson(`${base}/api/state`)).status === 200, WAIT, 100);
  log(`server on ${base}`);

  browser = await chromium.launch({
    executablePath: CHROMIUM,
    timeout: WAIT,
    // `rebind.test` resolves to the server, as an attacker's domain does after DNS rebinding.
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking', '--disable-component-update',
      '--disable-sync', '--no-first-run', '--host-resolver-rules=MAP rebind.test 127.0.0.1'],
  });
  const context = await browser.newContext({ viewport: { width: 1200, height: 900 }, deviceScaleFactor: 1 });
  context.setDefaultTimeout(WAIT);
  // Every Content-Security-Policy violation on our pages (besides the console message Chromium prints).
  await context.addInitScript(() => {
    window.__csp = [];
    document.addEventListener('securitypolicyviolation', (e) => window.__csp.push(`${e.violatedDirective} ${e.blockedURI}`));
  });
  const page = await context.newPage();
  const problems = [];
  page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
  let expect400 = false; // while the test itself answers a submission with 400
  page.on('console', (m) => {
    if (m.type() === 'error' && !(expect400 && /status of 400/.test(m.text()))) problems.push(`console error: ${m.text()}`);
  });
  page.on('requestfailed', (r) => problems.push(`request failed: ${r.url()} ${r.failure() && r.failure().errorText}`));
  // Only the server itself: the page must not load anything from elsewhere.
  const foreign = [];
  page.on('request', (r) => { if (!r.url().startsWith(base) && !r.url().startsWith('data:')) foreign.push(r.url()); });

  const home = await page.goto(base + '/', { waitUntil: 'load', timeout: WAIT });
  const hh = home.headers();
  check(/default-src 'none'/.test(hh['content-security-policy'] || '') && /frame-ancestors 'none'/.test(hh['content-security-policy']),
    `the page has no (strict) Content-Security-Policy: ${hh['content-security-policy']}`);
  check(hh['x-frame-options'] === 'DENY' && hh['x-content-type-options'] === 'nosniff' && hh['referrer-policy'] === 'no-referrer',
    `security headers missing: ${JSON.stringify(hh)}`);
  for (const id of ['maze', 'heatmap', 'round', 'submit', 'undo', 'restart', 'status', 'progress', 'history', 'simulate', 'steps']) {
    check(await page.locator('#' + id).count() === 1, `the page has no #${id}`);
  }
  await page.waitForFunction(() => window.edirl && window.edirl.play && window.edirl.play.round === 1, null, { timeout: WAIT });
  const play1 = await page.evaluate(() => window.edirl.play);
  log(`round 1 maze (${play1.env}):\n    ${play1.grid.join('\n    ')}`);

  // Arrow keys must not scroll the page: the handler prevents their default action.
  await page.evaluate(() => {
    window.__notPrevented = [];
    window.addEventListener('keydown', (e) => { if (!e.defaultPrevented) window.__notPrevented.push(e.key); });
  });
  const steps = () => page.locator('#steps').innerText().then((t) => Number(t.trim()));
  const pos = () => page.evaluate(() => window.edirl.play.pos);

  // Keys work without clicking first; undo and restart.
  check(await steps() === 0, 'the step counter does not start at 0');
  await page.keyboard.press('ArrowDown');
  await page.keyboard.press('d');
  await page.keyboard.press(' ');
  check(await steps() === 3, `after 3 key presses the counter shows ${await steps()}`);
  await page.keyboard.press('Backspace');
  check(await steps() === 2, `Backspace: counter ${await steps()}, expected 2`);
  await page.click('#undo');
  check(await steps() === 1, `Undo button: counter ${await steps()}, expected 1`);
  await page.click('#move-east');
  await page.click('#move-stay');
  check(await steps() === 3, `on-screen buttons: counter ${await steps()}, expected 3`);
  await page.keyboard.press('r');
  check(await steps() === 0, `R: counter ${await steps()}, expected 0`);
  check(await pos() === play1.start, 'R did not put the agent back at the start');
  await page.keyboard.press('s');
  await page.click('#restart');
  check(await steps() === 0, `Restart button: counter ${await steps()}, expected 0`);
  // A drag across the maze is a swipe: one step.
  await page.locator('#maze').scrollIntoViewIfNeeded();
  const box = await page.locator('#maze').boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width / 2 + 40, box.y + box.height / 2 + 5, { steps: 4 });
  await page.mouse.move(box.x + box.width / 2 + 80, box.y + box.height / 2 + 8, { steps: 4 });
  await page.mouse.up();
  check(await steps() === 1, `a swipe: counter ${await steps()}, expected 1`);
  await page.keyboard.press('R');
  check(await steps() === 0, 'restart after the swipe');
  // Enter with no steps sends nothing.
  await page.keyboard.press('Enter');
  await sleep(300);
  check((await getJson(`${base}/api/state`)).body.n_demos === 0, 'Enter with an empty walk recorded a demonstration');
  log('undo, restart, buttons, swipe: ok');

  // Walk to a goal with real key presses.
  const route = pathToGoal(play1.grid, play1.start);
  check(route, 'no goal is reachable in the proposed maze');
  for (const a of route.actions) await page.keyboard.press(KEY_OF[a]);
  check(await steps() === route.actions.length, `walked ${route.actions.length} steps but the counter shows ${await steps()}`);
  check(await pos() === route.goal, `the agent is at ${await pos()}, not at the goal ${route.goal}`);
  const notPrevented = await page.evaluate(() => window.__notPrevented);
  check(notPrevented.length === 0, `keys not handled by the page (they would scroll it): ${notPrevented.join(', ')}`);
  check(/goal/.test(await page.locator('#where').innerText()), 'the page does not say the agent is on a goal');
  log(`walked ${route.actions.length} steps to goal state ${route.goal}`);

  // A server error is shown, and the walk is kept.
  expect400 = true;
  await page.route('**/api/demonstrations', (r) => r.fulfill({ status: 400, contentType: 'application/json', body: '{"error": "test: the server said no"}' }));
  await page.click('#submit');
  await page.waitForSelector('#error:not([hidden])', { timeout: WAIT });
  check((await page.locator('#error').innerText()).includes('the server said no'), 'the error message is not shown');
  check(await steps() === route.actions.length, 'a failed submission lost the walk');
  await page.unroute('**/api/demonstrations');
  expect400 = false;
  log('error display: ok');

  // Record whether the progress bar is ever shown.
  await page.evaluate(() => {
    window.__sawProgress = false;
    const p = document.getElementById('progress');
    const look = () => { if (!p.hidden) window.__sawProgress = true; };
    new MutationObserver(look).observe(document.getElementById('status'), { attributes: true, childList: true, subtree: true });
  });
  await page.click('#submit');
  // (a) the server recorded it.
  const st1 = await until('the server to record the demonstration', async () => {
    const s = (await getJson(`${base}/api/state`)).body;
    return s.n_demos >= 1 && s;
  });
  check(st1.n_demos === 1, `the server has ${st1.n_demos} demonstrations, expected 1`);
  const demo = st1.history.find((r) => r.round === 1).demonstrations[0];
  check(demo && demo.source === 'human', 'round 1 has no human demonstration');
  check(JSON.stringify(demo.actions) === JSON.stringify(route.actions), `recorded actions ${demo.actions} differ from the walk ${route.actions}`);
  check(demo.states[demo.states.length - 1] === route.goal, 'the recorded trajectory does not end at the goal');
  log('(a) the server recorded the demonstration');
  await page.waitForSelector('#error[hidden]', { state: 'attached', timeout: WAIT });

  // (c) the next maze and a heatmap.
  await page.waitForFunction(() => window.edirl.play && window.edirl.play.round === 2
    && document.getElementById('heatmap').dataset.ready === 'true'
    && /Round 2/.test(document.getElementById('round').textContent), null, { timeout: WAIT });
  // (b) progress was shown, or the job had finished by the time the page looked.
  const sawProgress = await page.evaluate(() => window.__sawProgress);
  const st2 = (await getJson(`${base}/api/state`)).body;
  check(sawProgress || (st2.job.state === 'idle' && st2.history.length === 2), 'no progress shown and the job did not finish');
  check(st2.job.state !== 'failed', `the job failed: ${st2.job.message}`);
  log(`(b) progress bar shown: ${sawProgress}; job ${st2.job.state}`);
  check(await steps() === 0, 'the walk was not cleared for the new maze');
  const play2 = await page.evaluate(() => window.edirl.play);
  check(play2.env === st2.proposal.env, 'the page plays a different maze from the proposal');
  const heatPixels = await page.evaluate(() => {
    const c = document.getElementById('heatmap');
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let red = 0;
    for (let i = 0; i < d.length; i += 4) if (d[i] > 150 && d[i + 1] < 60 && d[i + 2] < 60) red++;
    return red;
  });
  check(heatPixels > 100, 'the heatmap has no red cells: is it drawn?');
  log(`(c) round 2 maze (${play2.env}) and the heatmap are shown`);

  // (d) the history lists round 1 with its trajectory and estimate.
  await page.waitForSelector('#history-round-1 .demos li[data-source="human"]', { timeout: WAIT });
  const r1 = await page.locator('#history-round-1').innerText();
  check(r1.includes(`${route.actions.length} step`), `history round 1 does not mention the ${route.actions.length}-step walk: ${r1}`);
  check(await page.locator('#history-round-1 canvas.hist-maze').count() === 1, 'history round 1 has no maze');
  check(await page.locator('#history-round-1 canvas.hist-heat').count() === 1, 'history round 1 has no estimate');
  check(await page.locator('#history-round-2').count() === 1, 'history lacks round 2');
  const order = await page.locator('#history .round-item').evaluateAll((xs) => xs.map((x) => Number(x.dataset.round)));
  check(JSON.stringify(order) === JSON.stringify([2, 1]), `history order ${order}, expected newest first`);
  log('(d) the history shows round 1 with its trajectory and estimate');

  // The screenshot: round 2 walked to a goal (not yet submitted), the estimate after round 1, the history.
  const route2 = pathToGoal(play2.grid, play2.start);
  if (route2) for (const a of route2.actions) await page.keyboard.press(KEY_OF[a]);
  await sleep(1300); // let the "new maze" highlight fade
  fs.mkdirSync(path.dirname(SHOT), { recursive: true });
  await page.screenshot({ path: SHOT, fullPage: true });
  log(`screenshot: ${SHOT}`);
  await page.keyboard.press('r');

  // The simulated expert, in the same round, while the person is half-way through a walk: the walk is kept when
  // the next maze arrives (the page offers to switch).
  check(await page.locator('#simulate').isVisible(), 'the "Ask the simulated expert" button is hidden although can_simulate');
  await page.keyboard.press('ArrowDown');
  await page.keyboard.press('ArrowDown');
  await page.click('#simulate');
  await until('the simulated demonstration', async () => (await getJson(`${base}/api/state`)).body.n_demos === 2);
  await page.waitForSelector('#history-round-2 .demos li[data-source="simulated"]', { timeout: WAIT });
  log('simulated expert: recorded in round 2');
  const st3 = await until('round 3', async () => {
    const s = (await getJson(`${base}/api/state`)).body;
    return s.proposal.round === 3 && s.job.state !== 'running' && s;
  });
  check(st3.job.state !== 'failed', `the job failed: ${st3.job.message}`);
  if (st3.proposal.env !== play2.env) {
    await page.waitForSelector('#newmaze:not([hidden])', { timeout: WAIT });
    check(await steps() === 2 && (await page.evaluate(() => window.edirl.play.round)) === 2, 'the walk in progress was dropped when round 3 arrived');
    await page.click('#newmaze-play');
    await page.waitForFunction(() => window.edirl.play.round === 3, null, { timeout: WAIT });
    check(await steps() === 0, 'switching to the new maze did not clear the walk');
    check(await page.locator('#newmaze').isHidden(), 'the "new maze" notice stays after switching');
  } else {
    await page.waitForFunction(() => window.edirl.play.round === 3, null, { timeout: WAIT });
    check(await steps() === 2, 'the walk in progress was dropped when round 3 (the same maze) arrived');
  }
  log(`round 3 proposed (${st3.proposal.env === play2.env ? 'the same maze' : 'a new maze, switched to'})`);

  // A failed job is shown with its message (the state is doctored by the test).
  await page.route('**/api/state', async (r) => {
    const res = await r.fetch();
    const body = await res.json();
    body.job = { state: 'failed', message: 'test: out of luck', progress: 0 };
    await r.fulfill({ response: res, json: body });
  });
  await page.waitForSelector('#status[data-state="failed"]', { timeout: WAIT });
  check((await page.locator('#status').innerText()).includes('out of luck'), 'the failed job\'s message is not shown');
  check(await page.locator('#retry').isVisible(), 'no "Try again" button for a failed job');
  await page.unroute('**/api/state');
  log('failed job display: ok');

  // A phone: no horizontal scrolling, tapping the buttons moves.
  const phone = await browser.newContext({ viewport: { width: 390, height: 844 }, deviceScaleFactor: 2, isMobile: true, hasTouch: true });
  phone.setDefaultTimeout(WAIT);
  const mob = await phone.newPage();
  mob.on('pageerror', (e) => problems.push(`phone page error: ${e.message}`));
  await mob.goto(base + '/', { waitUntil: 'load', timeout: WAIT });
  await mob.waitForFunction(() => window.edirl && window.edirl.play, null, { timeout: WAIT });
  await mob.waitForSelector('#history .round-item', { timeout: WAIT });
  const overflow = await mob.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
  check(overflow <= 0, `on a phone the page is ${overflow}px wider than the screen`);
  await mob.tap('#move-east');
  await mob.tap('#move-south');
  check(Number((await mob.locator('#steps').innerText()).trim()) === 2, 'tapping the buttons on a phone did not move');
  await phone.close();
  log('phone layout: ok');

  const csp = await page.evaluate(() => window.__csp);
  check(csp.length === 0, `the page broke its Content-Security-Policy: ${csp.join('; ')}`);
  log('Content-Security-Policy: no violations');

  await crossSite(base, port);

  check(foreign.length === 0, `the page requested outside resources: ${foreign.join(', ')}`);
  check(problems.length === 0, `the browser reported problems:\n  ${problems.join('\n  ')}`);
}

// Another site's page tries to drive the server through the browser; a DNS-rebinding name tries to read it.
// Nothing may be recorded or started.
async function crossSite(base, port) {
  const before = (await getJson(`${base}/api/state`)).body;
  const start = before.start_state;
  const demo = JSON.stringify({ env: before.proposal.env, steps: [[start, 0]], end: start });
  const evilPage = `<!doctype html><html><body>
<iframe name="sink"></iframe>
<form id="f" method="POST" action="${base}/api/simulate" target="sink" enctype="text/plain"><input name='{"a":' value='1}'></form>
<iframe id="app" src="${base}/"></iframe>
<script>
window.results = {};
(async () => {
  // A form post (the classic CSRF), a no-cors text/plain fetch (no preflight), a JSON fetch (preflighted).
  document.getElementById('f').submit();
  try {
    const r = await fetch(${JSON.stringify(base + '/api/demonstrations')}, { method: 'POST', mode: 'no-cors', headers: { 'content-type': 'text/plain' }, body: ${JSON.stringify(demo)} });
    window.results.nocors = r.type;
  } catch (e) { window.results.nocors = 'error'; }
  try {
    const r = await fetch(${JSON.stringify(base + '/api/propose')}, { method: 'POST', headers: { 'content-type': 'application/json' }, body: '{}' });
    window.results.cors = 'status ' + r.status;
  } catch (e) { window.results.cors = 'blocked'; }
  window.results.done = true;
})();
</script></body></html>`;
  const evilPort = await freePort();
  evilServer = http.createServer((req, res) => {
    res.writeHead(200, { 'content-type': 'text/html; charset=utf-8' });
    res.end(evilPage);
  });
  await new Promise((r) => evilServer.listen(evilPort, '127.0.0.1', r));
  const ctx = await browser.newContext();
  ctx.setDefaultTimeout(WAIT);
  const evil = await ctx.newPage();
  const sent = [];
  const evilConsole = [];
  evil.on('console', (m) => evilConsole.push(m.text()));
  evil.on('response', (r) => { if (r.url().startsWith(base)) sent.push(`${r.request().method()} ${r.url().slice(base.length)} ${r.status()}`); });
  await evil.goto(`http://127.0.0.1:${evilPort}/`, { waitUntil: 'load', timeout: WAIT });
  await evil.waitForFunction(() => window.results && window.results.done, null, { timeout: WAIT });
  await sleep(500); // let the form post land
  const results = await evil.evaluate(() => window.results);
  check(results.cors === 'blocked', `a cross-site JSON fetch was not blocked by the browser: ${results.cors}`);
  // The framed app must not have run (frame-ancestors 'none' / X-Frame-Options).
  const framed = evil.frames().find((f) => f.url().startsWith(base));
  const appRan = framed ? await framed.evaluate(() => !!window.edirl).catch(() => false) : false;
  check(!appRan, 'another site could frame the page');
  check(evilConsole.some((m) => /frame-ancestors|X-Frame-Options/.test(m)), `no framing refusal in the console: ${evilConsole.join(' | ')}`);
  // Whatever reached the server was refused.
  for (const r of sent) check(!/^POST .* 2\d\d$/.test(r), `a cross-site request was accepted: ${r}`);
  log(`cross-site page: form, no-cors (${results.nocors}) and CORS (${results.cors}) requests refused or blocked; framing blocked; server saw: ${sent.join(', ') || 'nothing'}`);

  // DNS rebinding: the attacker's name now points at the server; the server refuses that Host.
  const rebound = await evil.goto(`http://rebind.test:${port}/api/state`, { timeout: WAIT });
  check(rebound.status() === 403, `a request under a rebound host name got ${rebound.status()}`);
  const page2 = await evil.goto(`http://rebind.test:${port}/`, { timeout: WAIT });
  check(page2.status() === 403, `the page under a rebound host name got ${page2.status()}`);
  log('DNS rebinding: Host rebind.test refused (403)');
  await ctx.close();
  evilServer.close();

  const after = (await getJson(`${base}/api/state`)).body;
  check(after.n_demos === before.n_demos, `cross-site requests recorded ${after.n_demos - before.n_demos} demonstrations`);
  check(after.history.length === before.history.length && after.job.state !== 'running', 'cross-site requests started a job');
}

const overall = setTimeout(() => {
  if (finished) return;
  console.error(`FAIL: the test took longer than ${OVERALL / 1000} s`);
  killServer();
  console.log('web: 0 passed, 1 failed');
  process.exit(1);
}, OVERALL);

let ok = false;
try {
  await main();
  ok = true;
} catch (e) {
  console.error(`FAIL: ${e instanceof TestFailure ? e.message : e.stack || e}`);
  if (serverLog.trim()) console.error(`server output:\n${serverLog.trim()}`);
}
finished = true;
clearTimeout(overall);
if (browser) await Promise.race([browser.close().catch(() => {}), sleep(10_000)]);
killServer();
if (tmp) {
  if (ok && !process.env.KEEP_SESSION) fs.rmSync(tmp, { recursive: true, force: true });
  else console.error(`session kept in ${tmp}`);
}
log(`done in ${((Date.now() - t0) / 1000).toFixed(1)} s`);
console.log(ok ? 'web: 1 passed, 0 failed' : 'web: 0 passed, 1 failed');
process.exit(ok ? 0 : 1);
