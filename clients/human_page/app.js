// navchat's play page: a host view (create games, join links) and one seat view (navigator or guide).
// Everything shown is set with textContent: nothing a player types can become markup.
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
                                body: body ? JSON.stringify(body) : undefined});
  const data = await res.json().catch(() => ({error: res.statusText}));
  if (!res.ok) throw new Error(data.error || res.statusText);
  return data;
}

// ---- A seat ----

const seat = params.get('seat');
let version = 0, state = null, mapVersion = -1, errorNote = '', confirmStopFor = null;

async function poll() {
  while (true) {
    try {
      const s = await call('GET', `/api/state?seat=${encodeURIComponent(seat)}&since=${version}`);
      const changed = s.version !== version;
      version = s.version;
      if (changed || !state) { state = s; render(); }
      if (s.end) return;
    } catch (e) {
      statusLine.textContent = 'Connection: ' + e.message;
      await new Promise(r => setTimeout(r, 2000));
      if (String(e.message).startsWith('seat:')) return;
    }
  }
}

async function act(body) {
  try {
    body.prompt = state.prompt.id;
    await call('POST', `/api/act?seat=${encodeURIComponent(seat)}`, body);
    errorNote = '';
  } catch (e) {
    errorNote = e.message;
    render();
  }
}

function dialogueSection(s) {
  const sec = el('section', {id: 'dialogue'}, el('h2', {text: 'Dialogue'}));
  if (!s.dialogue.length && !s.pending_question) sec.append(el('p', {class: 'muted', text: 'No questions yet.'}));
  for (const t of s.dialogue) {
    const who = t.speaker === s.seat ? 'You' : (t.speaker === 'navigator' ? 'Navigator' : 'Guide');
    sec.append(el('div', {class: 'turn ' + t.speaker}, el('b', {text: who + ':'}), ' ', el('span', {text: t.text})));
  }
  if (s.pending_question) {
    const who = s.seat === 'navigator' ? 'You' : 'Navigator';
    sec.append(el('div', {class: 'turn navigator pending'}, el('b', {text: who + ':'}), ' ',
                  el('span', {text: s.pending_question}), el('span', {class: 'waiting', text: '  (waiting for the answer)'})));
  }
  return sec;
}

function mapSection(s) {
  const sec = el('section', {id: 'map'}, el('h2', {text: s.seat === 'guide' ? 'The house (only you see the path)' : 'Where you have been'}));
  sec.append(el('img', {class: 'map', alt: 'map', src: `/api/map.png?seat=${encodeURIComponent(seat)}&v=${s.version}`}));
  return sec;
}

function textForm(label, button, onSend) {
  const box = el('textarea', {id: 'text', rows: 2, maxlength: 500, placeholder: label});
  const send = () => { const t = box.value.trim(); if (t) onSend(t); };
  box.addEventListener('keydown', e => { if (e.key === 'Enter' && !e.shiftKey) { e.preventDefault(); send(); } });
  setTimeout(() => box.focus(), 0);
  return el('div', {class: 'form'}, box, el('button', {id: 'send', onclick: send, text: button}));
}

function navigatorView(v) {
  const sec = el('section', {id: 'view'}, el('h2', {text: 'What you see'}));
  let here = `You are in the ${v.room}`;
  if (v.floors > 1) here += ` (floor ${v.floor} of ${v.floors})`;
  here += `, ${v.facing}.`;
  if (v.objects.length) here += ` It has: ${v.objects.join(', ')}.`;
  sec.append(el('p', {id: 'here', text: here}));
  const sights = v.around.filter(a => a.rooms.length)
      .map(a => `${a.direction}: ${a.rooms.join(', ')}` + (a.objects.length ? ` (${a.objects.join(', ')})` : ''));
  sec.append(el('p', {text: 'In sight: ' + (sights.length ? sights.join('; ') : 'no other room') + '.'}));
  return sec;
}

function renderNavigatorPrompt(p) {
  const v = p.view, out = [navigatorView(v)];
  if (p.kind === 'question') {
    out.push(el('section', {id: 'prompt'}, el('h2', {text: 'Ask the guide a question'}),
                textForm('Where should I go?', 'Ask', t => act({text: t}))));
    return out;
  }
  const sec = el('section', {id: 'prompt'}, el('h2', {text: 'Your move'}));
  sec.append(el('p', {class: 'muted', text: `${v.actions} actions taken, ${v.actions_left} left, ${v.questions_left} questions left.`}));
  if (p.note) sec.append(el('p', {class: 'note', text: p.note}));
  const moves = el('div', {class: 'moves'});
  for (const m of v.moves) {
    let t = `${m.n}. ${m.direction}, ${m.distance} m, ` + (m.climb > 0 ? 'up the stairs to the ' : m.climb < 0 ? 'down the stairs to the ' : '') +
            m.room + (m.door && !m.climb ? ' (door)' : '');
    moves.append(el('button', {class: 'move', 'data-n': m.n, onclick: () => act({move: m.n}), text: t}));
  }
  if (!v.moves.length) moves.append(el('p', {class: 'muted', text: 'Nothing to move to.'}));
  sec.append(moves);
  const turns = el('div', {class: 'turns'});
  for (const [a, label] of [['left', '⟲ turn left'], ['right', 'turn right ⟳'], ['up', 'look up'], ['down', 'look down'], ['forward', 'forward']]) {
    turns.append(el('button', {'data-action': a, onclick: () => act({action: a}), text: label}));
  }
  sec.append(turns);
  const ask = el('button', {id: 'ask', onclick: () => act({ask: true}), text: 'Ask a question'});
  if (v.questions_left <= 0) ask.setAttribute('disabled', '');
  if (confirmStopFor === p.id) {
    // Stopping ends the game and scores it: asked twice, so a slip of the finger cannot end it.
    sec.append(el('div', {class: 'confirm', id: 'stop-confirm-box'},
        el('p', {text: `Stop here? The game ends and is scored: the ${state.target} must be in this room.`}),
        el('div', {class: 'actions'},
           el('button', {id: 'stop-confirm', onclick: () => act({stop: true}), text: 'Yes, stop here'}),
           el('button', {id: 'stop-cancel', onclick: () => { confirmStopFor = null; render(); }, text: 'Keep looking'}))));
  } else {
    sec.append(el('div', {class: 'actions'}, ask,
        el('button', {id: 'stop', onclick: () => { confirmStopFor = p.id; render(); }, text: 'Stop here: the target is in this room'})));
  }
  out.push(sec);
  return out;
}

function renderGuidePrompt(p) {
  const v = p.view;
  const sec = el('section', {id: 'prompt'}, el('h2', {text: 'Answer the navigator'}));
  sec.append(el('p', {text: `The navigator is in the ${v.room}.` + (v.reachable ? ' The next steps of the shortest path (only you see them):' : '')}));
  const steps = el('ol', {class: 'steps'});
  for (const s of v.steps) steps.append(el('li', {text: s.replace(/^\d+\.\s*/, '')}));
  sec.append(steps);
  if (v.goal) sec.append(el('p', {id: 'goal', text: v.goal}));
  sec.append(el('p', {}, el('b', {text: 'Question: '}), el('span', {id: 'question', text: v.question})));
  sec.append(textForm('Your answer', 'Answer', t => act({text: t})));
  return [sec];
}

function render() {
  const s = state;
  document.title = (s.status === 'your turn' ? '● Your turn — ' : s.status === 'ended' ? 'Game over — ' : '') + `navchat — ${s.seat} (${s.game})`;
  statusLine.textContent = s.status === 'your turn' ? 'Your turn' : s.status === 'ended' ? 'Game over' : s.status[0].toUpperCase() + s.status.slice(1);
  statusLine.className = s.status === 'your turn' ? 'turn' : 'wait';
  const left = el('div', {}), right = el('div', {});
  left.append(el('section', {id: 'role'}, el('h2', {text: s.seat === 'navigator' ? 'You are the navigator' : 'You are the guide'}),
      el('p', {text: s.seat === 'navigator' ? `Find the room with the ${s.target}. Ask the guide when you need help.`
                                          : `The navigator looks for the ${s.target}. Answer their questions.`}),
      el('p', {class: 'muted', text: `Game ${s.game}; the other player is ${s.other === 'person' ? 'a person' : 'an agent'}.`})));
  if (s.end) {
    const e = s.end;
    let t = `The game ended: ${e.reason}` + (e.abandoned ? ` (${e.abandoned})` : '') + `, after ${e.actions} actions and ${e.exchanges} questions.`;
    // An abandoned game did not end where its navigator chose to stop: never a success.
    if (e.score) t += ` Goal progress ${e.score.goal_progress.toFixed(1)} m; ` +
                      (e.reason === 'abandoned' ? 'not finished.' : e.score.success ? 'success.' : 'not in the goal room.');
    if (e.error) t += ' ' + e.error;
    left.append(el('section', {id: 'end'}, el('h2', {text: 'Game over'}), el('p', {text: t})));
  } else if (s.prompt) {
    const parts = s.seat === 'navigator' ? renderNavigatorPrompt(s.prompt) : renderGuidePrompt(s.prompt);
    left.append(...parts);
  } else {
    left.append(el('section', {id: 'prompt'}, el('p', {class: 'waiting', text: s.status[0].toUpperCase() + s.status.slice(1) + '…'})));
  }
  if (errorNote) left.append(el('p', {class: 'note', text: errorNote}));
  right.append(dialogueSection(s), mapSection(s));
  app.replaceChildren(left, right);
}

// ---- The host ----

const host = params.get('host');

async function hostMain() {
  statusLine.textContent = 'Host';
  const episodes = await call('GET', `/api/episodes?host=${encodeURIComponent(host)}`);
  const pick = el('select', {id: 'episode'});
  for (const e of episodes) pick.append(el('option', {value: e.id, text: `${e.id} — ${e.split}, ${e.scan}, find the ${e.target}`}));
  const who = name => {
    const s = el('select', {id: name});
    s.append(el('option', {value: 'person', text: 'a person'}), el('option', {value: 'agent', text: 'the agent'}));
    return s;
  };
  const nav = who('navigator'), guide = who('guide');
  guide.value = 'agent';
  const created = el('div', {id: 'created'});
  const list = el('tbody', {});
  const create = async () => {
    try {
      const g = await call('POST', `/api/games?host=${encodeURIComponent(host)}`, {episode: pick.value, navigator: nav.value, guide: guide.value});
      created.replaceChildren(el('p', {text: `Game ${g.game} created. Join links:`}),
          ...Object.entries(g.links).map(([s, l]) => el('p', {}, el('a', {href: l, class: 'join', 'data-seat': s, text: `${s} seat`}))));
      refresh();
    } catch (e) { created.replaceChildren(el('p', {class: 'note', text: e.message})); }
  };
  const refresh = async () => {
    const games = await call('GET', `/api/games?host=${encodeURIComponent(host)}`);
    list.replaceChildren(...games.map(g => el('tr', {}, el('td', {text: g.game}), el('td', {text: g.episode}),
        el('td', {text: `${g.navigator} / ${g.guide}`}), el('td', {text: g.running ? 'playing' : 'ended'}),
        el('td', {}, ...Object.entries(g.links).map(([s, l]) => el('a', {href: l, text: s + ' ', 'data-seat': s}))))));
  };
  app.replaceChildren(
      el('section', {}, el('h2', {text: 'New game'}),
         el('p', {}, el('label', {text: 'Episode '}), pick),
         el('p', {}, el('label', {text: 'Navigator: '}), nav, el('label', {text: '  Guide: '}), guide),
         el('button', {id: 'create', onclick: create, text: 'Create game'}), created),
      el('section', {}, el('h2', {text: 'Games'}),
         el('table', {}, el('thead', {}, el('tr', {}, ...['game', 'episode', 'navigator / guide', 'state', 'join'].map(h => el('th', {text: h})))), list)));
  refresh();
  setInterval(refresh, 3000);
}

if (seat) poll();
else if (host) hostMain().catch(e => { app.replaceChildren(el('p', {class: 'note', text: e.message})); });
else app.replaceChildren(el('p', {text: 'Open the host link that `navchat human web` printed, or a seat\'s join link.'}));
