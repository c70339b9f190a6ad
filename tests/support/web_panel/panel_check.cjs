'use strict';
// Opens mrac-gateway's web panel in Debian's Chromium (headless, driven by puppeteer-core from
// the pinned packages here) as a user would: the login page, a token typed in, the panel.
//   node panel_check.cjs viewer   URL TOKEN OUT.json [SCREENSHOT.png]
//     waits for the plotted data of the active run to advance, then writes what the page holds
//     and what it drew ({run, plotted: [{k0, k1, lo[4], hi[4]}], envelopes, fps, draws}), and
//     what a control the page makes anyway gets from the server (the reason it shows).
//   node panel_check.cjs operator URL TOKEN OUT.json [SCREENSHOT.png] PRESET DURATION_S
//     takes the lease and starts a run from the page's controls; writes the page's messages.
//   node panel_check.cjs shot URL TOKEN OUT.json SCREENSHOT.png K READY_FILE
//     logged in, writes READY_FILE, waits for the next run's plotted data to pass sample K,
//     and keeps a screenshot (the main job's: a payload-change run).
//   node panel_check.cjs scan-shot URL TOKEN OUT.json SCREENSHOT.png LINES READY_FILE
//     the same for a scan: once the page's frame has LINES lines.
//   node panel_check.cjs hold URL TOKEN OUT.json - N SECONDS
//     N panels open at once (each in a browser context of its own: a window, seen) for
//     SECONDS; each one's frame rate, latency to the plot and what it lost
//     (tests/bench/web_panel_bench.sh).
// The test (tests/gateway/test_web.py) judges what this wrote against the run's own samples.
const fs = require('fs');
const puppeteer = require('puppeteer-core');

const [mode, url, tokenArg, out, shot, preset, duration] = process.argv.slice(2);
// TOKEN '-': from NANOMRAC_WEB_TOKEN (not on a command line others can read).
const token = tokenArg === '-' ? process.env.NANOMRAC_WEB_TOKEN || '' : tokenArg;
const [, , , , , kMin, readyFile] = process.argv.slice(2);

// Polled from here (page.evaluate every 100 ms): puppeteer's waitForFunction never saw a
// condition come true in any page once a browser had several browser contexts (hold).
async function until(page, what, fn, arg, timeoutMs = 60000) {
  const end = Date.now() + timeoutMs;
  let last = null;
  for (;;) {
    try {
      if (await page.evaluate(fn, arg)) return;
    } catch (e) {
      last = e;  // a navigation under way: asked again
    }
    if (Date.now() > end) throw new Error('the page: not ' + what + ' within ' + timeoutMs / 1000 + ' s' + (last ? ' (' + last.message + ')' : ''));
    await new Promise((r) => setTimeout(r, 100));
  }
}

// Until the page has drawn `n` more frames than now.
async function drawnMore(page, n) {
  const d0 = await page.evaluate(() => window.nanomracPanel.draws());
  await until(page, 'drawing ' + n + ' more frames', (d) => window.nanomracPanel.draws() >= d, d0 + n);
}

(async () => {
  const browser = await puppeteer.launch({
    executablePath: process.env.NANOMRAC_CHROMIUM || '/usr/bin/chromium',
    headless: true,
    // The test stack's own CA signs the gateway's certificate: trusted here as the user's
    // browser would be told to trust it (TLS is still the only way in).
    acceptInsecureCerts: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-dev-shm-usage', '--window-size=1280,1400'],
  });
  const result = {mode};
  try {
    const page = await browser.newPage();
    page.setDefaultNavigationTimeout(120000);
    await page.setViewport({width: 1280, height: 1400});
    page.on('pageerror', (e) => { (result.page_errors = result.page_errors || []).push(String(e)); });
    await page.goto(url + '/', {waitUntil: 'domcontentloaded'});
    result.redirected_to = new URL(page.url()).pathname;  // no session yet: the login page
    await page.type('#token', token);
    await Promise.all([page.waitForNavigation({waitUntil: 'domcontentloaded'}), page.click('#go')]);
    await until(page, 'logged in', () => window.nanomracPanel && document.getElementById('me').textContent !== '');
    result.me = await page.$eval('#me', (e) => e.textContent);
    result.controls_shown = await page.$eval('#controls', (e) => !e.hidden);
    if (mode === 'hold') {
      const n = Number(kMin), seconds = Number(readyFile);
      const pages = [page];
      // Each panel a user's own: a browser context (its own window, seen, its own session), as
      // ten laptops would have it. Tabs of one window would be hidden, and a hidden page gets
      // no live data (the page pauses it).
      for (let i = 1; i < n; ++i) {
        const t0 = Date.now();
        const ctx = await browser.createBrowserContext();
        const p = await ctx.newPage();
        p.setDefaultNavigationTimeout(120000);
        await p.setViewport({width: 1280, height: 1400});
        await p.goto(url + '/', {waitUntil: 'domcontentloaded'});
        await p.type('#token', token);
        await Promise.all([p.waitForNavigation({waitUntil: 'domcontentloaded'}), p.click('#go')]);
        pages.push(p);
        process.stderr.write('panel ' + (i + 1) + ' of ' + n + ' open in ' + (Date.now() - t0) + ' ms\n');
      }
      for (const [i, p] of pages.entries())
        await until(p, 'showing a run (panel ' + (i + 1) + ' of ' + n + ')', () => window.nanomracPanel.envelopes().length > 0)
          .catch(async (e) => {
            const s = await p.evaluate(() => ({run: window.nanomracPanel.run(), messages: window.nanomracPanel.messages(), env: P.env.length, axis: P.axis, bin: P.bin, ws: P.ws && P.ws.readyState, lost: P.lost, dirty: P.dirty, arrivals: P.arrivals.length, draws: P.draws,
              visible: document.visibilityState, status: !!window.nanomracPanel.status()})).catch((x) => String(x));
            throw new Error(e.message + ': ' + JSON.stringify(s));
          });
      // The figures of the time held, all pages open (not of each page's opening).
      for (const p of pages) await p.evaluate(() => window.nanomracPanel.resetLatency());
      fs.writeFileSync(out + '.ready', 'ready\n');
      await new Promise((r) => setTimeout(r, 1000 * seconds));
      result.pages = [];
      for (const p of pages)
        result.pages.push(await p.evaluate(() => ({fps: window.nanomracPanel.framesPerSecond(), draws: window.nanomracPanel.draws(),
          lost: Number(document.getElementById('lost').textContent), latency: window.nanomracPanel.latency(),
          dropped: window.nanomracPanel.dropped(), visible: document.visibilityState})));
    } else if (mode === 'shot' || mode === 'scan-shot') {
      fs.writeFileSync(readyFile, 'ready\n');
      if (mode === 'shot') {
        await until(page, 'past sample ' + kMin, (k) => {
          const e = window.nanomracPanel.envelopes();
          return e.length && e[e.length - 1][0] >= k;
        }, Number(kMin), 180000);
      } else {
        await until(page, 'drawing ' + kMin + ' lines of a scan', (n) => window.nanomracPanel.scanLines() >= n, Number(kMin), 180000);
      }
      await until(page, 'drawing what it holds', () => !window.nanomracPanel.pending());  // then the screenshot
      await page.screenshot({path: shot, fullPage: true});
      result.run = await page.evaluate(() => window.nanomracPanel.run());
    } else if (mode === 'viewer') {
      await until(page, 'showing a run', () => window.nanomracPanel.run() > 0 && window.nanomracPanel.envelopes().length > 0);
      const first = await page.evaluate(() => {
        const e = window.nanomracPanel.envelopes();
        return {run: window.nanomracPanel.run(), last_k: e[e.length - 1][0]};
      });
      await until(page, 'advancing', (k) => {
        const e = window.nanomracPanel.envelopes();
        return e.length && e[e.length - 1][0] > k + 4000;
      }, first.last_k);
      await drawnMore(page, 30);  // thirty more frames drawn (the fps figure has a second of them)
      Object.assign(result, await page.evaluate(() => ({
        run: window.nanomracPanel.run(),
        plotted: window.nanomracPanel.plotted(),
        envelopes: window.nanomracPanel.envelopes(),
        estimates: window.nanomracPanel.estimates(),
        fps: window.nanomracPanel.framesPerSecond(),
        draws: window.nanomracPanel.draws(),
        status: window.nanomracPanel.status(),
      })));
      result.first_last_k = first.last_k;
      if (shot) await page.screenshot({path: shot, fullPage: true});
      // A 1 s window: finer envelopes than the blocks' (the server's bins of the page's width),
      // drawn once they cover the window.
      await page.evaluate(() => window.nanomracPanel.setWindow(1));
      await until(page, 'drawing a 1 s window from fine envelopes', () => {
        const c = window.nanomracPanel.plotted();
        const f = window.nanomracPanel.fine();
        return window.nanomracPanel.bin() > 0 && f.length && c.length > 500 && c[0].k0 >= f[0][0];
      });
      Object.assign(result, await page.evaluate(() => ({
        bin: window.nanomracPanel.bin(),
        plotted_fine: window.nanomracPanel.plotted(),
        latency: window.nanomracPanel.latency(),
      })));
      // A control the viewer's page does not offer, made anyway: the server's answer, as shown.
      await page.evaluate(() => window.nanomracPanel.control('StopRun', {request_id: 'viewer-tries'}));
      result.refusal = await page.$eval('#message', (e) => e.textContent);
    } else {
      await page.click('#lease-take');
      await until(page, 'holding the lease', () => document.getElementById('message').textContent.startsWith('AcquireLease: done'));
      await page.select('#preset', preset);
      await page.$eval('#duration', (e, v) => { e.value = v; }, duration);
      await page.click('#start');
      await until(page, 'started', () => /StartRun: /.test(document.getElementById('message').textContent));
      result.message = await page.$eval('#message', (e) => e.textContent);
      await until(page, 'showing the run', () => window.nanomracPanel.run() > 0 && window.nanomracPanel.envelopes().length > 0);
      result.run = await page.evaluate(() => window.nanomracPanel.run());
      if (shot) await page.screenshot({path: shot, fullPage: true});
      await page.click('#lease-release');
    }
    result.messages = await page.evaluate(() => window.nanomracPanel.messages());
  } catch (e) {
    result.error = String(e && e.stack || e);
  } finally {
    await browser.close();
    fs.writeFileSync(out, JSON.stringify(result));
  }
})();
