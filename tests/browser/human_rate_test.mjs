// The rating page (`navchat human rate`) in headless Chromium (Debian's /usr/bin/chromium), driven by
// playwright-core. Usage: node human_rate_test.mjs --bin BUILD_DIR [--screenshots DIR]
//
// Two real games.jsonl files: a generated world's val_unseen played by navchat up's teacher navigator (A,
// 6 games) and by its random navigator (B, the first 5), the world's own dialogues as the human ones. Two
// raters judge by a rule of the sources (the test knows a dialogue by its text; the page does not say):
// grammatical prefers human over A over B, fluent prefers human and calls A and B equal. Checked: the
// episode missing from B is left out; each rater's order is their own and kept over a reload and a server
// restart; a reload mid-item resumes it; nothing is recorded twice (a repeated, an early and two
// concurrent posts); a kill -9 with a half-written last line resumes with the line cut; every recorded
// judgement names the source that was shown where the rater clicked; no rater response names a source,
// file, policy or episode; --summary gives the rule's figures with Wilson intervals; bad input files are
// refused naming FILE:LINE; the HTTP front's headers, Host check and body bound; tap targets at 390 px.
import {spawn, execFileSync, spawnSync} from 'node:child_process';
import {createInterface} from 'node:readline';
import fs from 'node:fs';
import http from 'node:http';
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
const tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'navchat-rate-'));
const children = [];
let browser = null;
let passed = 0;
function ok(what) { passed++; console.log('ok -', what); }

function start(argv) {
  const child = spawn(navchat, argv, {stdio: ['ignore', 'pipe', 'pipe']});
  children.push(child);
  let err = '';
  child.stderr.on('data', d => { err += d; });
  return new Promise((resolve, reject) => {
    const rl = createInterface({input: child.stdout});
    rl.once('line', line => resolve({child, info: JSON.parse(line), err: () => err}));
    child.once('exit', code => reject(new Error(`navchat ${argv.join(' ')} exited ${code}: ${err}`)));
  });
}
async function stop(p, signal = 'SIGINT') {
  const exited = new Promise(r => p.child.once('exit', r));
  p.child.kill(signal);
  await exited;
}
function fails(argv, pattern) {
  const r = spawnSync(navchat, argv, {encoding: 'utf8'});
  assert.notEqual(r.status, 0, `navchat ${argv.join(' ')} should fail`);
  assert.match(r.stderr, pattern);
}
// A raw request, Host header and all (fetch sets Host itself).
function raw(port, {method = 'GET', url = '/', headers = {}, body} = {}) {
  return new Promise((resolve, reject) => {
    const req = http.request({host: '127.0.0.1', port, method, path: url, headers}, res => {
      let data = '';
      res.on('data', d => { data += d; });
      res.on('end', () => resolve({status: res.statusCode, headers: res.headers, body: data}));
    });
    req.on('error', reject);
    if (body !== undefined) req.write(body);
    req.end();
  });
}
// Wilson score interval, 95 %, in percent rounded to 0.1 (as --summary prints).
function wilson(k, n) {
  const z = 1.959963984540054, p = k / n, d = 1 + z * z / n;
  const c = (p + z * z / (2 * n)) / d, h = z / d * Math.sqrt(p * (1 - p) / n + z * z / (4 * n * n));
  const r = x => Math.round(x * 1000) / 10;
  return {percent: r(p), ci95: [r(Math.max(0, c - h)), r(Math.min(1, c + h))]};
}

try {
  // --- Two models' games on a generated world (real navchat eval runs).
  const world = path.join(tmp, 'world');
  execFileSync(navchat, ['world', 'generate', '--out', world, '--houses', '4', '--seed', '1']);
  const games = {};
  for (const [label, policy, limit] of [['A', 'teacher', '0'], ['B', 'random', '5']]) {
    const logs = path.join(tmp, `logs-${label}`);
    const up = await start(['up', '--data', world, '--log-dir', logs, '--navigator-policy', policy]);
    execFileSync(navchat, ['eval', '--coordinator', up.info.coordinator, '--token-file', path.join(logs, 'tokens.json'),
                           '--split', 'val_unseen', '--out', path.join(tmp, `eval-${label}`), '--limit', limit, '--quiet']);
    await stop(up);
    games[label] = path.join(tmp, `eval-${label}`, 'games.jsonl');
  }
  const refs = path.join(world, 'cvdn', 'val_unseen.json');
  // What the test knows and the page must not say: which text is whose.
  const lines = f => fs.readFileSync(f, 'utf8').trim().split('\n').map(l => JSON.parse(l));
  const whose = new Map();  // dialogue text (turns joined by \n) -> source
  const text = {A: {}, B: {}, human: {}};
  for (const label of ['A', 'B']) {
    for (const l of lines(games[label])) {
      const t = l.record.exchanges.flatMap(e => [e.question, e.answer]).filter(Boolean).join('\n');
      text[label][l.episode_id] = t;
    }
  }
  for (const g of JSON.parse(fs.readFileSync(refs))) text.human[String(g.idx)] = g.dialog_history.map(t => t.message).join('\n');
  for (const [label, byEp] of Object.entries(text)) for (const t of Object.values(byEp)) {
    assert.ok(!whose.has(t) || whose.get(t) === label, 'two sources wrote the same dialogue: the test could not tell them apart');
    whose.set(t, label);
  }
  assert.equal(Object.keys(text.A).length, 6);
  assert.equal(Object.keys(text.B).length, 5);
  ok('two real games.jsonl files: 6 teacher games (A), 5 random-navigator games (B)');

  // --- Bad input is refused naming the file and line.
  const A = fs.readFileSync(games.A, 'utf8').trim().split('\n');
  const bad = path.join(tmp, 'bad.jsonl');
  fs.writeFileSync(bad, [A[0], A[1], '{"ok": tru', A[3]].join('\n') + '\n');
  fails(['human', 'rate', '--games', bad, games.B, '--study', path.join(tmp, 'x')], new RegExp(`${bad}:3: not a JSON object`));
  fs.writeFileSync(bad, [A[0], JSON.stringify({...JSON.parse(A[1]), record: {exchanges: 'x'}})].join('\n') + '\n');
  fails(['human', 'rate', '--games', bad, games.B, '--study', path.join(tmp, 'x')], new RegExp(`${bad}:2: record: not a GameRecord`));
  fs.writeFileSync(bad, [A[0], A[1], A[0]].join('\n') + '\n');
  fails(['human', 'rate', '--games', games.B, bad, '--study', path.join(tmp, 'x')], new RegExp(`${bad}:3: episode '\\d+' \\(history all\\) again: first at line 1`));
  const badRefs = path.join(tmp, 'refs.json');
  fs.writeFileSync(badRefs, JSON.stringify(JSON.parse(fs.readFileSync(refs)).map(g => ({...g, target: 'bathtub'}))));
  fails(['human', 'rate', '--games', games.A, games.B, '--references', badRefs, '--study', path.join(tmp, 'x')],
        /--references .*refs\.json: element \d+: episode '\d+' is .*\/bathtub there .* not the file these games were played from/);
  assert.ok(!fs.existsSync(path.join(tmp, 'x', 'study.json')), 'a refused study writes nothing');
  ok('malformed lines, a record that is no GameRecord, a repeated episode, a foreign references file: refused naming FILE:LINE');

  // --- The study: A, B and human; 2 raters, 8 of the 15 items each.
  const study = path.join(tmp, 'study');
  const rateArgs = ['human', 'rate', '--games', games.A, games.B, '--references', refs, '--study', study,
                    '--raters', '2', '--per-rater', '8', '--seed', '7', '--listen', '127.0.0.1:0'];
  let server = await start(rateArgs);
  const info = server.info;
  assert.equal(info.episodes, 5, 'the episode B has no game of is left out');
  assert.deepEqual(info.skipped, {'no ok game in B': 1});
  assert.equal(info.items, 15);
  assert.equal(info.per_rater, 8);
  assert.deepEqual(info.raters_per_item, {min: 1, max: 2}, '2 x 8 of 15 items: one item twice');
  assert.equal(info.cut_dialogues, 0);
  assert.equal(info.created, true);
  assert.equal((fs.statSync(path.join(study, 'study.json')).mode & 0o777).toString(8), '600', 'study.json holds the tokens: 0600');
  const base = info.host.slice(0, info.host.indexOf('/?'));
  const port = Number(new URL(base).port);
  ok('5 episodes paired (one not in B), 15 items, 8 per rater');

  browser = await chromium.launch({executablePath: '/usr/bin/chromium', args: ['--no-sandbox']});
  const wide = await browser.newContext({viewport: {width: 1280, height: 900}});
  const narrow = await browser.newContext({viewport: {width: 390, height: 844}, isMobile: true, hasTouch: true});

  // --- The host page: the raters' links and progress.
  const hostPage = await wide.newPage();
  await hostPage.goto(info.host);
  await hostPage.waitForSelector('a.join[data-seat="r2"]');
  const links = {};
  for (const s of ['r1', 'r2']) links[s] = await hostPage.locator(`a.join[data-seat="${s}"]`).getAttribute('href');
  assert.deepEqual(links, Object.fromEntries(info.raters.map(r => [r.seat, new URL(r.link).pathname + new URL(r.link).search])));
  await hostPage.screenshot({path: path.join(shots, 'rate-host-1280.png')});
  ok('the host page lists both raters\' join links');

  // Every rater response, searched afterwards for what must not be there.
  const traffic = [];
  const watch = page => page.on('response', async res => {
    const url = res.url();
    traffic.push({url, body: url.includes('/api/') ? await res.text().catch(() => '') : ''});
  });
  const r1 = await wide.newPage(), r2 = await narrow.newPage();
  watch(r1);
  watch(r2);
  const rank = {human: 3, A: 2, B: 1};
  const seen = {r1: [], r2: []};  // per position: [left source, right source]
  async function shown(page) {
    const d = [];
    for (const n of [1, 2]) {
      const t = await page.$$eval(`section.dialogue[data-n="${n}"] .turn span`, els => els.map(e => e.textContent));
      assert.ok(whose.has(t.join('\n')), `dialogue ${n} is one of the sources' dialogues as written: ${t.join(' | ')}`);
      d.push(whose.get(t.join('\n')));
    }
    return d;
  }
  async function position(page) {
    return Number((await page.textContent('#status')).match(/^Pair (\d+) of 8$/)[1]);
  }
  // Judges the pair on the page by the rule; returns the position judged.
  async function judge(page, seat) {
    await page.waitForSelector('section.dialogue');
    const n = await position(page);
    const [left, right] = await shown(page);
    seen[seat][n - 1] = [left, right];
    const better = rank[left] > rank[right] ? '1' : '2';
    await page.click(`button[data-question="grammatical"][data-value="${better}"]`);
    const pairAB = new Set([left, right]).has('human') ? false : true;
    await page.click(`button[data-question="fluent"][data-value="${pairAB ? 'equal' : better}"]`);
    await page.click('#send');
    await page.waitForFunction(k => {
      const s = document.getElementById('status').textContent;
      return s !== `Pair ${k} of 8`;
    }, n);
    return n;
  }
  await r1.goto(base + links.r1);
  await r2.goto(base + links.r2);
  for (let i = 0; i < 3; i++) assert.equal(await judge(r1, 'r1'), i + 1);
  await r1.screenshot({path: path.join(shots, 'rate-rater-1280.png'), fullPage: true});
  // A choice made and then a reload: the same item again, nothing recorded.
  await r1.click('button[data-question="grammatical"][data-value="1"]');
  const before = await shown(r1);
  await r1.reload();
  await r1.waitForSelector('section.dialogue');
  assert.equal(await position(r1), 4, 'a reload resumes at the item not yet judged');
  assert.deepEqual(await shown(r1), before, 'the same two dialogues, in the same order');
  assert.equal(await r1.locator('button[aria-pressed="true"]').count(), 0);
  ok('a reload mid-item shows the same pair, same order; the unsent choice is not recorded');
  for (let i = 0; i < 2; i++) assert.equal(await judge(r1, 'r1'), 4 + i);
  for (let i = 0; i < 2; i++) assert.equal(await judge(r2, 'r2'), i + 1);
  await r2.screenshot({path: path.join(shots, 'rate-rater-390.png'), fullPage: true});
  const small = await r2.$$eval('button, a, input, select, textarea',
                               els => els.filter(e => e.offsetParent !== null).map(e => [e.textContent.trim(), e.getBoundingClientRect().height])
                                         .filter(([, h]) => h < 32));
  assert.deepEqual(small, [], 'every control is at least 32 px tall at 390 px');
  const overflow = await r2.evaluate(() => document.documentElement.scrollWidth);
  assert.ok(overflow <= 390, `no sideways scrolling at 390 px (${overflow})`);
  ok('two raters at once (1280 and 390 px); controls at least 32 px tall at 390 px');

  // --- Nothing recorded twice.
  const seat1 = new URL(base + links.r1).searchParams.get('seat');
  const post = body => fetch(`${base}/api/judge?seat=${seat1}`, {method: 'POST', body: JSON.stringify(body)});
  assert.equal((await post({item: 5, grammatical: '1', fluent: '1'})).status, 409, 'a judged item again: 409');
  assert.equal((await post({item: 7, grammatical: '1', fluent: '1'})).status, 409, 'an item not yet shown: 409');
  const cur = await (await fetch(`${base}/api/item?seat=${seat1}`)).json();
  assert.equal(cur.item.n, 6);
  const srcOf = d => whose.get(d.map(t => t.text).join('\n'));
  const [l6, r6] = cur.item.dialogues.map(srcOf);
  seen.r1[5] = [l6, r6];
  const b6 = rank[l6] > rank[r6] ? '1' : '2';
  const body6 = {item: 6, grammatical: b6, fluent: [l6, r6].includes('human') ? b6 : 'equal'};
  const both = await Promise.all([post(body6), post(body6)]);
  assert.deepEqual(both.map(r => r.status).sort(), [200, 409], 'two posts of one item at once: one kept');
  const judgements = path.join(study, 'judgements.jsonl');
  let recorded = lines(judgements);
  assert.equal(recorded.length, 8);
  ok('a repeated, an early and two concurrent posts: each item recorded once');

  // --- The HTTP front: headers, Host check, bounds, strict bodies.
  const page = await raw(port);
  assert.equal(page.status, 200);
  assert.match(page.headers['content-security-policy'], /default-src 'self'/);
  assert.equal(page.headers['x-content-type-options'], 'nosniff');
  assert.equal(page.headers['x-frame-options'], 'DENY');
  assert.equal(page.headers['referrer-policy'], 'no-referrer');
  assert.equal((await raw(port, {headers: {Host: 'evil.example'}})).status, 421, 'a foreign Host: 421');
  const seat2 = new URL(base + links.r2).searchParams.get('seat');
  const big = await raw(port, {method: 'POST', url: `/api/judge?seat=${seat2}`, headers: {'Content-Type': 'application/json'},
                               body: JSON.stringify({item: 3, grammatical: '1', fluent: '1', pad: 'x'.repeat(4000)})});
  assert.equal(big.status, 413, 'a body over the bound: 413');
  const extra = await fetch(`${base}/api/judge?seat=${seat2}`, {method: 'POST', body: JSON.stringify({item: 3, grammatical: '1', fluent: '1', model: 'A'})});
  assert.equal(extra.status, 400);
  assert.match((await extra.json()).error, /unknown field 'model'/);
  const wrong = await fetch(`${base}/api/judge?seat=${seat2}`, {method: 'POST', body: JSON.stringify({item: 3, grammatical: 'A', fluent: '1'})});
  assert.equal(wrong.status, 400);
  assert.match((await wrong.json()).error, /grammatical/);
  const huge = await fetch(`${base}/api/judge?seat=${seat2}`, {method: 'POST', body: JSON.stringify({item: 4294967299, grammatical: '1', fluent: '1'})});
  assert.equal(huge.status, 400, 'an item number past int: 400, not item 3');
  assert.equal((await fetch(`${base}/api/item?seat=${seat2}x`)).status, 403);
  assert.equal((await fetch(`${base}/api/item?seat=${info.host.split('host=')[1]}`)).status, 403, 'the host token is no seat');
  assert.equal((await fetch(`${base}/api/study?host=${seat2}`)).status, 403, 'a seat token is not the host token');
  assert.equal(lines(judgements).length, 8, 'refused posts record nothing');
  ok('security headers, Host check (421), body bound (413), unknown and wrong fields (400), tokens (403)');

  // --- kill -9, a half-written last line, the same command again: resumes.
  await stop(server, 'SIGKILL');
  fs.appendFileSync(judgements, '{"rater":"r2","position":3,"epis');
  server = await start(rateArgs);
  assert.equal(server.info.created, false);
  assert.equal(server.info.judgements, 8);
  assert.equal(server.info.host, info.host.replace(base, server.info.host.slice(0, server.info.host.indexOf('/?'))),
               'the same host token after a restart');
  assert.match(server.err(), /half-written last line \(32 bytes/);
  assert.ok(fs.readFileSync(judgements, 'utf8').endsWith('}\n'), 'the torn line is cut');
  const base2 = server.info.host.slice(0, server.info.host.indexOf('/?'));
  for (const p of [r1, r2]) await p.goto(base2 + new URL(p.url()).pathname + new URL(p.url()).search);
  assert.equal(await position(r1), 7);
  assert.equal(await position(r2), 3);
  ok('after kill -9 and a torn last line: same links, the line cut, both raters resume where they were');
  fails(rateArgs, /another navchat human rate serves .*study/);
  fails(['human', 'rate', '--games', games.B, games.A, '--study', study], /study\.json was made with other --games/);
  fails(['human', 'rate', '--study', study, '--per-rater', '3'], /was made with other --per-rater/);
  fails(['human', 'rate', '--study', study, '--raters', '1'], /--raters 1: the study has 2 already/);
  ok('a study is resumed only with the flags it was made with');

  // --- Both raters to the end.
  while (!(await r1.$('#finished'))) await judge(r1, 'r1');
  while (!(await r2.$('#finished'))) await judge(r2, 'r2');
  assert.match(await r2.textContent('#finished'), /You judged 8 pairs/);
  await r2.screenshot({path: path.join(shots, 'rate-done-390.png')});
  recorded = lines(judgements);
  assert.equal(recorded.length, 16);
  const keys = new Set(recorded.map(j => `${j.rater}/${j.position}`));
  assert.equal(keys.size, 16, 'no rater position twice');
  const study_ = JSON.parse(fs.readFileSync(path.join(study, 'study.json')));
  for (const j of recorded) {
    const [left, right] = seen[j.rater][j.position - 1];
    assert.deepEqual(j.shown, [left, right], `${j.rater} ${j.position}: the recorded order is the one shown`);
    const rater = study_.raters.find(r => r.seat === j.rater);
    const item = study_.items[rater.items[j.position - 1]];
    assert.equal(j.episode, study_.episodes[item.episode].id);
    assert.deepEqual([...j.pair].sort(), [left, right].sort());
    const best = rank[left] > rank[right] ? left : right;
    assert.equal(j.grammatical, best, `${j.rater} ${j.position}: grammatical names the source clicked`);
    assert.equal(j.fluent, j.pair.includes('human') ? best : 'equal');
  }
  const order = s => seen[s].map(([l, r]) => [l, r].sort().join('-')).join(' ');
  assert.notEqual(study_.raters[0].items.join(), study_.raters[1].items.join(), 'each rater has an order of their own');
  const aLeft = recorded.filter(j => j.pair.includes('A')).map(j => j.shown[0] === 'A');
  assert.ok(aLeft.includes(true) && aLeft.includes(false), 'A is shown on either side');
  await hostPage.goto(server.info.host);
  await hostPage.waitForFunction(() => document.querySelectorAll('tr[data-seat] .done').length === 2);
  await hostPage.setViewportSize({width: 390, height: 844});
  await hostPage.screenshot({path: path.join(shots, 'rate-host-390.png'), fullPage: true});
  const hostSmall = await hostPage.$$eval('a, button', els => els.filter(e => e.offsetParent !== null)
                                             .map(e => e.getBoundingClientRect().height).filter(h => h < 32));
  assert.deepEqual(hostSmall, [], 'the host page\'s links are at least 32 px tall at 390 px');
  ok(`16 judgements, each naming the source shown where the rater clicked; orders r1: ${order('r1')}; r2: ${order('r2')}`);

  // --- Blind: no rater response or URL names a source, a file, a policy or an episode.
  const api = traffic.filter(t => t.url.includes('/api/'));
  assert.ok(api.length >= 16, `${api.length} API responses`);
  const all = traffic.map(t => t.url + '\n' + t.body).join('\n');
  for (const word of ['"A"', '"B"', '"human"', 'eval-A', 'eval-B', 'games.jsonl', 'val_unseen', 'teacher', 'random',
                      'scripted', 'policy', 'episode', 'scan', 'pair', 'shown', 'swapped', tmp]) {
    assert.ok(!all.includes(word), `a rater response carries ${word}`);
  }
  for (const t of api.filter(t => t.url.includes('/api/item'))) {
    const j = JSON.parse(t.body);
    assert.deepEqual(Object.keys(j).sort(), ['done', 'item', 'seat', 'total']);
    if (j.item) assert.deepEqual(Object.keys(j.item).sort(), ['dialogues', 'n', 'target']);
    for (const u of [new URL(t.url)]) assert.deepEqual([...u.searchParams.keys()], ['seat']);
  }
  ok(`${api.length} rater API responses name no source, file, policy or episode`);

  // --- The paper's figures.
  const summary = execFileSync(navchat, ['human', 'rate', '--study', study, '--summary']).toString().trim().split('\n').map(l => JSON.parse(l));
  assert.equal(summary[0].judgements, 16);
  assert.equal(summary[0].interval, 'Wilson score, 95 %');
  const count = (x, y) => recorded.filter(j => j.pair.includes(x) && j.pair.includes(y)).length;
  const row = (pair, q) => summary.find(s => s.pair === pair && s.question === q);
  const nAB = count('A', 'B'), nHA = count('human', 'A'), nHB = count('human', 'B');
  assert.equal(nAB + nHA + nHB, 16);
  assert.ok(nAB > 0 && nHA > 0 && nHB > 0, `every pair judged: ${nAB} ${nHA} ${nHB}`);
  assert.deepEqual(row('A vs B', 'grammatical').A_at_least_B, {k: nAB, n: nAB, ...wilson(nAB, nAB)});
  assert.deepEqual(row('A vs B', 'grammatical').B_at_least_A, {k: 0, n: nAB, ...wilson(0, nAB)});
  assert.deepEqual(row('A vs B', 'fluent').B_at_least_A, {k: nAB, n: nAB, ...wilson(nAB, nAB)});
  assert.equal(row('A vs B', 'fluent').equal, nAB);
  for (const [pair, n] of [['human vs A', nHA], ['human vs B', nHB]]) {
    for (const q of ['grammatical', 'fluent']) {
      const r = row(pair, q);
      assert.deepEqual(r[`human_at_least_${pair.slice(-1)}`], {k: n, n, ...wilson(n, n)});
      assert.deepEqual(r[`${pair.slice(-1)}_at_least_human`], {k: 0, n, ...wilson(0, n)});
    }
  }
  assert.match(row('A vs B', 'grammatical').text, new RegExp(`A is equally or more grammatical than B in 100.0 % of ${nAB} judgements \\(95 % Wilson interval`));
  ok(`--summary: the rule's figures with Wilson intervals (A vs B ${nAB}, human vs A ${nHA}, human vs B ${nHB})`);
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
