'use strict';
// The login page: the token goes in a POST body (never in a URL), the gateway answers with a
// session cookie (HttpOnly: this script never sees it).
document.getElementById('login').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  const why = document.getElementById('why');
  why.textContent = '';
  try {
    const r = await fetch('/api/login', {
      method: 'POST',
      headers: {'Content-Type': 'application/json', 'X-Requested-With': 'nanomrac'},
      body: JSON.stringify({token: document.getElementById('token').value}),
    });
    const j = await r.json();
    if (!r.ok) {
      why.textContent = j.message || ('HTTP ' + r.status);
      return;
    }
    location.href = '/';
  } catch (e) {
    why.textContent = String(e);
  }
});
