// navchat's rating page: a host view (the raters' links and progress) and a rater view (one pair of
// dialogues at a time, two questions). The rater is never told which model made which dialogue: the
// server sends the two dialogues as "1" and "2" and keeps the rest. Every text is set with textContent.
'use strict';

const params = new URLSearchParams(location.search);
const app = document.getElementById('app');
const statusLine = document.getElementById('status');

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === 'onclick') e.addEventListener('click', v);
    else if (k === 'text') e.textContent = v;
    else e.setAttribute(k, v);
  }
  for (const c of children) if (c != null) e.append(c);
  return e;
}

async function call(method, url, body) {
  const res = await fetch(url, {method, headers: body ? {'Content-Type': 'application/json'} : {},
                                body: body ? JSON.stringify(body) : undefined, cache: 'no-store'});
  const data = await res.json().catch(() => ({error: res.statusText}));
  if (!res.ok) {
    const e = new Error(data.error || res.statusText);
    e.status = res.status;
    throw e;
  }
  return data;
}

// ---- A rater ----

const seat = params.get('seat');
let current = null;                       // the server's view: {seat, done, total, item}
const choice = {grammatical: null, fluent: null};
let sending = false, note = '';

const QUESTIONS = [
  ['grammatical', 'Which dialogue is more grammatically correct?'],
  ['fluent', 'Which dialogue is more fluent (reads more like natural English)?'],
];

function dialogueSection(n, turns) {
  const s = el('section', {class: 'dialogue', 'data-n': String(n), 'aria-label': `Dialogue ${n}`},
               el('h2', {text: `Dialogue ${n}`}));
  for (const t of turns) {
    s.append(el('div', {class: `turn ${t.speaker}`}, el('b', {text: t.speaker === 'navigator' ? 'Navigator' : 'Guide'}),
                ' ', el('span', {text: t.text})));
  }
  return s;
}

function renderRater() {
  app.replaceChildren();
  const c = current;
  const progress = el('progress', {max: String(c.total), value: String(c.done), 'aria-label': 'progress'});
  if (!c.item) {
    statusLine.textContent = `${c.done} of ${c.total} judged`;
    document.title = 'navchat — rating done';
    app.append(el('section', {id: 'finished'},
      el('h2', {text: 'All done — thank you.'}),
      el('p', {text: `You judged ${c.total} pair${c.total === 1 ? '' : 's'} of dialogues. You can close this page.`}),
      progress));
    return;
  }
  const it = c.item;
  statusLine.textContent = `Pair ${it.n} of ${c.total}`;
  document.title = `navchat — rating ${it.n}/${c.total}`;
  app.append(el('section', {id: 'intro'},
    el('p', {}, 'A navigator looks for the ', el('b', {id: 'target', text: it.target}),
       ' in a house and asks a guide, who can see the way, for directions. Read both dialogues and judge ',
       el('em', {text: 'their language only'}), ', not whether the directions are right.'),
    progress));
  app.append(el('div', {class: 'pair'}, dialogueSection(1, it.dialogues[0]), dialogueSection(2, it.dialogues[1])));
  const form = el('section', {id: 'judge'});
  for (const [key, text] of QUESTIONS) {
    const group = el('div', {class: 'choices', role: 'group', 'aria-label': text});
    for (const [value, label] of [['1', 'Dialogue 1'], ['equal', 'About the same'], ['2', 'Dialogue 2']]) {
      group.append(el('button', {type: 'button', 'data-question': key, 'data-value': value,
                                 'aria-pressed': String(choice[key] === value),
                                 onclick: () => { choice[key] = value; note = ''; renderRater(); }}, label));
    }
    form.append(el('div', {class: 'question'}, el('h3', {text}), group));
  }
  const ready = choice.grammatical !== null && choice.fluent !== null;
  const send = el('button', {type: 'button', id: 'send', class: 'primary', onclick: submit},
                  it.n === c.total ? 'Submit the last pair' : 'Submit and show the next pair');
  if (!ready || sending) send.disabled = true;
  form.append(send, el('p', {class: 'note', id: 'note', role: 'alert', text: note}));
  app.append(form);
}

async function load() {
  try {
    const c = await call('GET', `/api/item?seat=${encodeURIComponent(seat)}`);
    const changed = !current || !current.item || !c.item || current.item.n !== c.item.n;
    current = c;
    if (changed) { choice.grammatical = null; choice.fluent = null; }
    renderRater();
  } catch (e) {
    app.replaceChildren(el('section', {}, el('p', {class: 'note', text: e.message})));
    if (e.status !== 403) setTimeout(load, 3000);
  }
}

async function submit() {
  if (sending || !current || !current.item) return;
  sending = true;
  renderRater();
  try {
    await call('POST', `/api/judge?seat=${encodeURIComponent(seat)}`,
               {item: current.item.n, grammatical: choice.grammatical, fluent: choice.fluent});
    note = '';
  } catch (e) {
    // 409: judged already (another tab, a retry): the next one is shown.
    note = e.status === 409 ? '' : `Not saved: ${e.message}`;
  }
  sending = false;
  await load();
}

// ---- The host ----

const host = params.get('host');

async function renderHost() {
  let s;
  try {
    s = await call('GET', `/api/study?host=${encodeURIComponent(host)}`);
  } catch (e) {
    app.replaceChildren(el('section', {}, el('p', {class: 'note', text: e.message})));
    if (e.status !== 403) setTimeout(renderHost, 5000);
    return;
  }
  statusLine.textContent = `${s.judgements} judgements`;
  document.title = 'navchat — rating study';
  const rows = el('tbody');
  for (const r of s.raters) {
    const url = location.origin + r.link;
    rows.append(el('tr', {'data-seat': r.seat},
      el('td', {}, el('b', {text: r.seat})),
      el('td', {}, el('a', {class: 'join', 'data-seat': r.seat, href: r.link, target: '_blank', rel: 'noopener',
                            text: url})),
      el('td', {}, el('span', {class: r.done === r.total ? 'done' : '', text: `${r.done} / ${r.total}`}), ' ',
         el('progress', {max: String(r.total), value: String(r.done), 'aria-label': `${r.seat} progress`})),
      el('td', {class: 'muted', text: r.last ? r.last.replace('T', ' ').replace(/\.\d+Z$/, ' UTC') : 'not started'})));
  }
  app.replaceChildren(
    el('section', {id: 'study'},
      el('h2', {text: 'Rating study'}),
      el('p', {text: `${s.episodes} episodes, ${s.items} pairs of dialogues; each rater judges ${s.per_rater}, ` +
                     'in an order of their own. Give each rater their own link; a rater can reload or come back later ' +
                     'and carries on where they stopped.'}),
      el('table', {}, el('thead', {}, el('tr', {}, el('th', {text: 'rater'}), el('th', {text: 'link'}),
                                             el('th', {text: 'progress'}), el('th', {text: 'last judgement'}))),
         rows)));
  setTimeout(renderHost, 5000);
}

if (seat) load();
else if (host) renderHost();
else app.replaceChildren(el('section', {}, el('p', {text: 'Open your rater link (it carries ?seat=…).'})));
