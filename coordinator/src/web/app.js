// The job page: polls the coordinator's /api every second and draws what it says. The token
// comes from the address's fragment (#token=...), which the browser never sends to a server.
'use strict';

const POLL_MS = 1000;
const fragment = new URLSearchParams(location.hash.slice(1));
let token = fragment.get('token') || sessionStorage.getItem('grasp-token') || '';
if (fragment.get('token')) sessionStorage.setItem('grasp-token', token);
let selected = fragment.get('job');
// The finished job whose result is drawn (it never changes once done).
let drawn = null;

const $ = (id) => document.getElementById(id);

class Unauthorized extends Error {}

async function api(path, as = 'json') {
  const headers = token ? { Authorization: 'Bearer ' + token } : {};
  const response = await fetch(path, { headers, cache: 'no-store' });
  if (response.status === 401) throw new Unauthorized();
  if (!response.ok) {
    let message = response.statusText;
    try { message = (await response.json()).error; } catch (_) { /* not JSON */ }
    throw new Error(message);
  }
  if (as === 'json') return response.json();
  if (as === 'text') return response.text();
  return response.blob();
}

function cell(row, text, className) {
  const td = row.insertCell();
  td.textContent = text;
  if (className) td.className = className;
  return td;
}

function percent(evaluated, total) {
  return total > 0 ? Math.min(100, (100 * evaluated) / total) : 0;
}

function progressBar(evaluated, total) {
  const outer = document.createElement('div');
  outer.className = 'progress';
  const inner = document.createElement('div');
  inner.style.width = percent(evaluated, total) + '%';
  outer.appendChild(inner);
  return outer;
}

function renderJobs(jobs) {
  const body = $('jobs').tBodies[0];
  body.replaceChildren();
  for (const job of jobs) {
    const row = body.insertRow();
    row.dataset.id = job.id;
    row.dataset.state = job.state;
    row.dataset.evaluated = job.evaluated;
    cell(row, job.id).title = job.id;
    cell(row, job.kind);
    cell(row, job.part);
    cell(row, job.state, 'state ' + job.state);
    const progress = cell(row, '');
    progress.appendChild(progressBar(job.evaluated, job.total));
    progress.append(`${job.evaluated} / ${job.total}`);
    cell(row, new Date(job.submitted_ms).toLocaleString());
    row.addEventListener('click', () => select(job.id));
  }
}

function renderWorkers(workers) {
  const body = $('workers').tBodies[0];
  body.replaceChildren();
  for (const worker of workers) {
    const row = body.insertRow();
    row.dataset.health = worker.health;
    cell(row, worker.address);
    cell(row, worker.health, 'health-' + worker.health);
    cell(row, `${worker.busy_slots} / ${worker.slots}`);
    cell(row, worker.reason || '');
  }
}

function select(id) {
  selected = id;
  drawn = null;
  $('job-result').hidden = true;
  const params = new URLSearchParams(location.hash.slice(1));
  params.set('job', id);
  params.delete('token');
  history.replaceState(null, '', '#' + params.toString());
  refresh();
}

function number(id, value, digits) {
  const element = $(id);
  element.dataset.value = String(value);
  element.textContent = value.toFixed(digits);
}

function svgElement(name, attributes) {
  const element = document.createElementNS('http://www.w3.org/2000/svg', name);
  for (const [key, value] of Object.entries(attributes)) element.setAttribute(key, value);
  return element;
}

// The best grasp on the nominal part: the outline, the centre of mass, the jaw at its contact
// and the approach it pushes along (part coordinates, y up).
function drawBestGrasp(result) {
  const svg = $('best-grasp');
  svg.replaceChildren();
  const vertices = result.part.vertices;
  const best = result.best && result.grasps.find((g) => g.id === result.best.id);
  const xs = vertices.map((v) => v[0]);
  const ys = vertices.map((v) => v[1]);
  const size = Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys));
  const margin = 0.35 * size;
  const [x0, y0] = [Math.min(...xs) - margin, Math.min(...ys) - margin];
  const [w, h] = [Math.max(...xs) - x0 + margin, Math.max(...ys) - y0 + margin];
  svg.setAttribute('viewBox', `${x0} ${-(y0 + h)} ${w} ${h}`);
  const g = svgElement('g', { transform: 'scale(1,-1)' });
  svg.appendChild(g);
  const line = size / 200;
  g.appendChild(svgElement('polygon', {
    points: vertices.map((v) => v.join(',')).join(' '),
    fill: '#dbe8ff', stroke: '#1f3b73', 'stroke-width': 2 * line,
  }));
  const com = result.part.com;
  g.appendChild(svgElement('circle', { cx: com[0], cy: com[1], r: 4 * line, fill: '#c00000' }));
  if (!best) return;
  const [cx, cy] = best.contact;
  const [ax, ay] = best.approach;
  const reach = 0.3 * size;
  g.appendChild(svgElement('line', {
    x1: cx - ax * reach, y1: cy - ay * reach, x2: cx, y2: cy,
    stroke: '#2a9d5c', 'stroke-width': 2 * line, 'stroke-dasharray': `${4 * line} ${2 * line}`,
  }));
  const half = 0.12 * size;
  // The jaw face, across the approach at the contact.
  g.appendChild(svgElement('line', {
    x1: cx - ay * half, y1: cy + ax * half, x2: cx + ay * half, y2: cy - ax * half,
    stroke: '#2a9d5c', 'stroke-width': 5 * line, 'stroke-linecap': 'round',
  }));
  g.appendChild(svgElement('circle', { cx, cy, r: 4 * line, fill: '#1d2330' }));
  // The label sits outside the flipped group, so that it reads upright.
  const label = svgElement('text', {
    x: cx - ax * reach, y: -(cy - ay * reach), 'font-size': 9 * line, fill: '#1d2330',
  });
  label.textContent = `grasp ${best.id}, Q = ${best.q.toFixed(3)}`;
  svg.appendChild(label);
}

async function drawResult(id) {
  const text = await api(`/api/jobs/${encodeURIComponent(id)}/result.json`, 'text');
  const result = JSON.parse(text);
  $('download-result').href = URL.createObjectURL(new Blob([text], { type: 'application/json' }));
  $('download-result').download = `${id}-result.json`;
  const whisker = await api(`/api/jobs/${encodeURIComponent(id)}/whisker.svg`, 'blob');
  const whiskerUrl = URL.createObjectURL(whisker);
  $('whisker').src = whiskerUrl;
  $('download-whisker').href = whiskerUrl;
  $('download-whisker').download = `${id}-whisker.svg`;
  if (result.best) {
    $('best-id').textContent = String(result.best.id);
    $('best-id').dataset.value = String(result.best.id);
    number('best-q', result.best.q, 4);
    number('best-lower', result.best.q_lower95, 4);
    $('best-trials').textContent = `${result.best.successes} / ${result.best.trials}`;
  } else {
    $('best-id').textContent = 'none (no grasp succeeded)';
  }
  number('q-star', result.q_star, 4);
  $('grasp-count').textContent = String(result.grasps.length);
  drawBestGrasp(result);
  $('job-result').hidden = false;
}

async function downloadMatrix() {
  const blob = await api(`/api/jobs/${encodeURIComponent(selected)}/matrix`, 'blob');
  const link = document.createElement('a');
  link.href = URL.createObjectURL(blob);
  link.download = `${selected}-matrix.bin`;
  link.click();
}

async function renderJob(id) {
  const job = await api(`/api/jobs/${encodeURIComponent(id)}`);
  $('job').hidden = false;
  $('job-id').textContent = job.id;
  $('job-state').textContent = job.state;
  $('job-state').className = 'state ' + job.state;
  $('job-state').dataset.state = job.state;
  $('job-evaluated').textContent = String(job.evaluated);
  $('job-evaluated').dataset.value = String(job.evaluated);
  $('job-total').textContent = String(job.total);
  $('job-bar').style.width = percent(job.evaluated, job.total) + '%';
  $('job-error').textContent = job.error || '';
  $('download-matrix').hidden = !job.files.includes('matrix');
  if (job.files.includes('result.json') && drawn !== job.id) {
    drawn = job.id;
    await drawResult(job.id);
  }
}

let refreshing = false;

async function refresh() {
  // A slow answer is not overtaken by the next poll.
  if (refreshing) return;
  refreshing = true;
  try {
    const overview = await api('/api/overview');
    renderJobs(overview.jobs);
    renderWorkers(overview.workers);
    if (!selected && overview.jobs.length > 0) selected = overview.jobs[0].id;
    if (selected) await renderJob(selected);
    $('token-form').hidden = true;
    $('status').textContent = `grasp ${overview.version} · updated ${new Date().toLocaleTimeString()}`;
  } catch (error) {
    if (error instanceof Unauthorized) {
      $('token-form').hidden = false;
      $('status').textContent = 'a token is needed';
    } else {
      $('status').textContent = 'error: ' + error.message;
    }
  } finally {
    refreshing = false;
  }
}

$('token-form').addEventListener('submit', (event) => {
  event.preventDefault();
  token = $('token-input').value.trim();
  sessionStorage.setItem('grasp-token', token);
  refresh();
});
$('download-matrix').addEventListener('click', () => downloadMatrix().catch((e) => {
  $('status').textContent = 'error: ' + e.message;
}));

refresh();
setInterval(refresh, POLL_MS);
