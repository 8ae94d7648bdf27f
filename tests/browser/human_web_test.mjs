// The play page in headless Chromium (Debian's /usr/bin/chromium), driven by playwright-core.
// Usage: node human_web_test.mjs --bin BUILD_DIR [--screenshots DIR]
//
// On the built-in sample, against `navchat up`'s agents: a person-guide game to the end (the map on the
// page, a question shown, answers reaching the navigator); a person-navigator game to the end with a
// reload in the middle that resumes the seat, and none of its traffic carrying a viewpoint id or planner
// data; two games at once that do not mix; a seat token that opens nothing else; a question with markup
// shown as text; an idle seat that ends its game as abandoned, recorded.
import {spawn, execFileSync} from 'node:child_process';
import {createInterface} from 'node:readline';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import assert from 'node:assert/strict';
import {createRequire} from 'node:module';

const require = createRequire(import.meta.url);
const {chromium} = require('playwright-core');

const args = process.argv.slice(2);
const opt = name => { const i = args.indexOf(name); return i >= 0 ? args[i + 1] : undefined; };
const bin = path.resolve(opt('--bin'));
const shots = path.resolve(opt('--screenshots') || fs.mkdtempSync(path.join(os.tmpdir(), 'navchat-shots-')));
fs.mkdirSync(shots, {recursive: true});
const navchat = path.join(bin, 'clients', 'navchat');
const tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'navchat-web-'));
const children = [];
let browser = null;

function start(argv) {
  const child = spawn(navchat, argv, {stdio: ['ignore', 'pipe', 'pipe']});
  children.push(child);
  let err = '';
  child.stderr.on('data', d => { err += d; });
  return new Promise((resolve, reject) => {
    const rl = createInterface({input: child.stdout});
    rl.once('line', line => resolve({child, info: JSON.parse(line)}));
    child.once('exit', code => reject(new Error(`navchat ${argv[0]} exited ${code}: ${err}`)));
  });
}

async function api(base, method, url, body) {
  const res = await fetch(base + url, {method, body: body ? JSON.stringify(body) : undefined});
  return {status: res.status, body: await res.json()};
}

let passed = 0;
// True once the page's map <img> has loaded an image wider than minWidth (false after 30 s).
async function mapLoaded(page, minWidth) {
  return page.waitForFunction(w => {
    const img = document.querySelector('img.map');
    return img !== null && img.complete && img.naturalWidth > w;
  }, minWidth, {timeout: 30000}).then(() => true, () => false);
}

function ok(what) { passed++; console.log('ok -', what); }

try {
  // Every viewpoint id of the sample houses: none may reach the navigator's seat.
  execFileSync(navchat, ['sample', '--out', path.join(tmp, 'sample')]);
  const ids = [];
  const conn = path.join(tmp, 'sample', 'matterport', 'connectivity');
  for (const f of fs.readdirSync(conn).filter(f => f.endsWith('_connectivity.json'))) {
    for (const v of JSON.parse(fs.readFileSync(path.join(conn, f)))) ids.push(v.image_id);
  }
  assert.ok(ids.length > 10);

  await start(['up', '--log-dir', path.join(tmp, 'logs')]);
  const log = path.join(tmp, 'web.jsonl');
  const web = await start(['human', 'web', '--stack', path.join(tmp, 'logs'), '--listen', '127.0.0.1:0', '--log', log]);
  const hostLink = web.info.host;
  const base = hostLink.slice(0, hostLink.indexOf('/?'));
  const host = new URL(hostLink).searchParams.get('host');

  browser = await chromium.launch({executablePath: '/usr/bin/chromium', args: ['--no-sandbox']});
  const context = await browser.newContext({viewport: {width: 1200, height: 900}});

  // --- The host page creates a game: an agent navigator, a person guide.
  const hostPage = await context.newPage();
  await hostPage.goto(hostLink);
  await hostPage.selectOption('#navigator', 'agent');
  await hostPage.selectOption('#guide', 'person');
  await hostPage.click('#create');
  const guideLink = await hostPage.locator('a.join[data-seat="guide"]').getAttribute('href');
  assert.ok(guideLink.startsWith('/?seat='));
  ok('the host page creates a game and gives the guide seat a join link');

  // --- The guide seat: questions shown, the map, answers until the game ends.
  const guide = await context.newPage();
  await guide.goto(base + guideLink);
  await guide.waitForSelector('#question');
  // The map is fetched after the page renders (GET /api/map.png): wait for it to load, not for a moment.
  assert.ok(await mapLoaded(guide, 100), 'the map image is on the page');
  assert.match(await guide.textContent('#prompt'), /shortest path/);
  await guide.screenshot({path: path.join(shots, 'human-guide.png')});
  const answers = [], prompts = [];
  for (let i = 0; i < 25; i++) {
    const which = await Promise.race([
      guide.waitForSelector('#question', {timeout: 60000}).then(() => 'question'),
      guide.waitForSelector('#end', {timeout: 60000}).then(() => 'end')]);
    if (which === 'end') break;
    prompts.push(await guide.textContent('#prompt'));
    const text = i === 0 ? '<img src=x onerror="window.__xss=1">go left' : `answer ${i}: keep going`;
    answers.push(text);
    await guide.fill('#text', text);
    await guide.click('#send');
    await guide.waitForFunction(n => document.querySelectorAll('#dialogue .turn.guide').length >= n, answers.length, {timeout: 60000});
  }
  await guide.waitForSelector('#end', {timeout: 60000});
  assert.equal(await guide.evaluate(() => window.__xss), undefined, 'markup in an answer is not run');
  assert.ok((await guide.textContent('#dialogue')).includes('<img src=x onerror="window.__xss=1">go left'), 'shown as text');
  ok(`a person-guide game to the end: ${answers.length} answers, markup shown as text`);

  // The agent navigator made progress: it walked the graph from where it was at each exchange (it was
  // once put back at the start before every question), reached the goal room, and the export of its
  // record replays to the same score.
  if (prompts.length >= 2) assert.ok(new Set(prompts).size > 1, 'the guide saw the navigator move between questions');
  const first = JSON.parse(fs.readFileSync(log, 'utf8').trim().split('\n')[0]).record;
  assert.equal(first.end_reason, 'stopped', `the agent navigator stopped (${first.end_reason})`);
  assert.ok(first.score && first.score.success === true, `the agent navigator reached the goal: ${JSON.stringify(first.score)}`);
  assert.ok(first.score.goal_progress > 0, 'goal progress');
  const edges = new Map();
  for (const f of fs.readdirSync(conn).filter(f => f.endsWith('_connectivity.json'))) {
    const vps = JSON.parse(fs.readFileSync(path.join(conn, f)));
    vps.forEach(v => edges.set(v.image_id, new Set(vps.filter((_, j) => v.unobstructed[j]).map(u => u.image_id))));
  }
  const walk = first.trajectory.map(o => o.viewpoint).filter((v, i, a) => i === 0 || v !== a[i - 1]);
  for (let i = 1; i < walk.length; i++) {
    assert.ok(edges.get(walk[i - 1]).has(walk[i]), `trajectory step ${i}: ${walk[i - 1]} -> ${walk[i]} is no edge`);
  }
  assert.equal(new Set(walk).size, walk.length, `the teacher's walk revisits no viewpoint: ${walk.join(' ')}`);
  const firstLog = path.join(tmp, 'first.jsonl'), firstExport = path.join(tmp, 'first.json');
  fs.writeFileSync(firstLog, fs.readFileSync(log, 'utf8').trim().split('\n')[0] + '\n');
  execFileSync(navchat, ['human', 'export', '--log', firstLog, '--out', firstExport]);
  const game = JSON.parse(fs.readFileSync(firstExport))[0];
  assert.deepEqual(game.nav_steps, [game.start_pano.pano, ...walk.slice(walk[0] === game.start_pano.pano ? 1 : 0)]);
  const results = path.join(tmp, 'first-results.json');
  fs.writeFileSync(results, JSON.stringify([{inst_idx: game.idx, trajectory: game.nav_steps.map(v => [v, 0, 0])}]));
  const scored = execFileSync(navchat, ['score', '--data', path.join(tmp, 'sample'), '--episodes', firstExport,
                                        '--results', results]).toString().trim().split('\n').map(l => JSON.parse(l));
  assert.ok(Math.abs(scored[0].goal_progress - first.score.goal_progress) < 1e-6,
            `the export replays to GP ${scored[0].goal_progress}, the game scored ${first.score.goal_progress}`);
  assert.equal(scored[0].success, true);
  ok(`the agent navigator reached the goal (GP ${first.score.goal_progress.toFixed(2)} m, ${walk.length} viewpoints, a walk on the graph); its export replays to the same score`);

  // --- A person navigator against the agent guide; all of its seat's traffic watched.
  const created = await api(base, 'POST', `/api/games?host=${host}`, {episode: '0', navigator: 'person', guide: 'agent'});
  assert.equal(created.status, 200);
  const navLink = created.body.links.navigator;
  const nav = await context.newPage();
  const traffic = [];
  nav.on('response', async r => {
    if (r.url().includes('/api/') && !r.url().includes('map.png')) traffic.push(await r.text().catch(() => ''));
  });
  await nav.goto(base + navLink);
  await nav.waitForSelector('#text');
  assert.ok(await mapLoaded(nav, 50), 'the visited map');
  await nav.fill('#text', 'where is the plant?');
  await nav.click('#send');
  await nav.waitForSelector('button.move');
  await nav.screenshot({path: path.join(shots, 'human-navigator.png')});
  await nav.click('button.move[data-n="1"]');
  await nav.waitForFunction(() => /actions taken/.test(document.querySelector('#prompt')?.textContent || '') &&
                                  !/^0 actions/.test(document.querySelector('#prompt .muted')?.textContent || ''));
  // A reload resumes the seat where it was.
  const before = await nav.textContent('#prompt .muted');
  await nav.reload();
  await nav.waitForSelector('button.move');
  assert.equal(await nav.textContent('#prompt .muted'), before, 'the reloaded seat shows the same prompt');
  ok('a reload resumes the navigator seat');
  await nav.click('#ask');
  await nav.waitForSelector('#text');
  await nav.fill('#text', 'which way now?');
  await nav.click('#send');
  await nav.waitForFunction(() => document.querySelectorAll('#dialogue .turn.guide').length >= 2, null, {timeout: 60000});
  await nav.waitForSelector('#stop');
  assert.match(await nav.title(), /Your turn/, 'the tab title says whose turn it is');
  // Stop asks to be confirmed: "Keep looking" takes it back, "Yes, stop here" ends the game.
  await nav.click('#stop');
  await nav.waitForSelector('#stop-confirm');
  await nav.click('#stop-cancel');
  await nav.waitForSelector('#stop');
  assert.equal(await nav.locator('#end').count(), 0, 'a cancelled stop does not end the game');
  await nav.click('#stop');
  await nav.click('#stop-confirm');
  await nav.waitForSelector('#end');
  const all = traffic.join('\n');
  const leaked = ids.filter(id => all.includes(id));
  assert.deepEqual(leaked, [], 'no viewpoint id reaches the navigator seat');
  for (const word of ['"steps"', '"goal"', 'planner', 'end_panos', 'shortest path']) {
    assert.ok(!all.includes(word), `the navigator seat's traffic has ${word}`);
  }
  ok(`a person-navigator game to the end; ${traffic.length} responses carry no viewpoint id or planner data`);

  // --- Two games at once do not mix; a token opens its own seat only.
  const a = await api(base, 'POST', `/api/games?host=${host}`, {episode: '0', navigator: 'agent', guide: 'person'});
  const b = await api(base, 'POST', `/api/games?host=${host}`, {episode: '1', navigator: 'agent', guide: 'person'});
  const pa = await context.newPage(), pb = await context.newPage();
  await pa.goto(base + a.body.links.guide);
  await pb.goto(base + b.body.links.guide);
  await pa.waitForSelector('#question');
  await pb.waitForSelector('#question');
  await pb.fill('#text', 'answer in game two');
  await pb.click('#send');
  await pa.fill('#text', 'answer in game one');
  await pa.click('#send');
  await pa.waitForFunction(() => document.querySelectorAll('#dialogue .turn.guide').length >= 1);
  await pb.waitForFunction(() => document.querySelectorAll('#dialogue .turn.guide').length >= 1);
  const da = await pa.textContent('#dialogue'), db = await pb.textContent('#dialogue');
  assert.ok(da.includes('game one') && !da.includes('game two'), da);
  assert.ok(db.includes('game two') && !db.includes('game one'), db);
  const seatA = new URL(base + a.body.links.guide).searchParams.get('seat');
  const stateA = await api(base, 'GET', `/api/state?seat=${seatA}`);
  assert.equal(stateA.body.game, a.body.game);
  assert.equal((await api(base, 'GET', `/api/state?seat=${seatA}x`)).status, 403);
  assert.equal((await api(base, 'GET', `/api/games?host=${seatA}`)).status, 403, 'a seat token is not the host token');
  assert.equal((await api(base, 'POST', `/api/act?seat=${seatA}`, {prompt: -1, text: 'x'})).status, 409);
  ok('two games at once do not mix; a seat token opens that seat only');

  // --- An idle seat ends its game as abandoned, and the record is written.
  const idleWeb = await start(['human', 'web', '--stack', path.join(tmp, 'logs'), '--listen', '127.0.0.1:0',
                               '--log', path.join(tmp, 'idle.jsonl'), '--idle-seconds', '2']);
  const ib = idleWeb.info.host.slice(0, idleWeb.info.host.indexOf('/?'));
  const ih = new URL(idleWeb.info.host).searchParams.get('host');
  const g = await api(ib, 'POST', `/api/games?host=${ih}`, {episode: '0', navigator: 'agent', guide: 'person'});
  const seat = new URL(ib + g.body.links.guide).searchParams.get('seat');
  let state;
  for (let i = 0; i < 30; i++) {
    state = (await api(ib, 'GET', `/api/state?seat=${seat}&since=${state ? state.version : 0}`)).body;
    if (state.end) break;
  }
  assert.equal(state.end.reason, 'abandoned');
  assert.match(state.end.abandoned, /idle/);
  const idleRecords = fs.readFileSync(path.join(tmp, 'idle.jsonl'), 'utf8').trim().split('\n').map(l => JSON.parse(l));
  assert.equal(idleRecords.length, 1);
  assert.equal(idleRecords[0].record.end_reason, 'abandoned');
  ok('an idle seat ends the game as abandoned, recorded');
  // --end-reason keeps only the games that ended so.
  for (const [reason, count] of [['abandoned', 1], ['stopped', 0], ['stopped,abandoned', 1]]) {
    const out = path.join(tmp, `idle-${count}.json`);
    execFileSync(navchat, ['human', 'export', '--log', path.join(tmp, 'idle.jsonl'), '--end-reason', reason, '--out', out]);
    assert.equal(JSON.parse(fs.readFileSync(out)).length, count, `--end-reason ${reason}`);
  }
  assert.throws(() => execFileSync(navchat, ['human', 'export', '--log', path.join(tmp, 'idle.jsonl'), '--end-reason', 'lost',
                                             '--out', path.join(tmp, 'x.json')], {stdio: 'pipe'}), /end-reason 'lost'/);
  ok('export --end-reason filters by how games ended and refuses an unknown reason');

  // --- Every finished game was recorded, and the records export as CVDN games.
  const lines = fs.readFileSync(log, 'utf8').trim().split('\n').map(l => JSON.parse(l));
  assert.ok(lines.length >= 2, `${lines.length} records`);
  execFileSync(navchat, ['human', 'export', '--log', log, '--out', path.join(tmp, 'web.json')]);
  const exported = JSON.parse(fs.readFileSync(path.join(tmp, 'web.json')));
  assert.equal(exported.length, lines.length);
  ok(`${lines.length} games recorded and exported`);
  console.log(`${passed} passed, 0 failed`);
} catch (e) {
  console.error(e);
  console.log(`${passed} passed, 1 failed`);
  process.exitCode = 1;
} finally {
  if (browser) await browser.close().catch(() => {});
  for (const c of children.reverse()) c.kill('SIGINT');
  await new Promise(r => setTimeout(r, 1500));
  for (const c of children) { try { c.kill('SIGKILL'); } catch {} }
  fs.rmSync(tmp, {recursive: true, force: true});
}
