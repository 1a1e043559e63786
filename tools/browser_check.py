"""Render every page of a built book in headless Chromium, offline, and report what a reader would see broken.

Usage: python tools/browser_check.py HTML_DIR [--screenshots DIR] [--width 1280] [--height 2000]

HTML_DIR is a built book (``RUN/book/_build/html``).  Each page is opened from disk in Debian's
``chromium`` (``--headless``, driven through the DevTools protocol over ``--remote-debugging-pipe``:
no network port, no extra package), with every ``http(s)``/``ws(s)`` request blocked and every host
name unresolvable.  After the page has loaded and MathJax has typeset it, the check fails on

* ``mathjax``   a MathJax error (``mjx-merror``, "Math input error"), or math left untypeset;
* ``image``     an image that did not load;
* ``console``   a console error, an uncaught exception or a resource that failed to load;
* ``network``   any request that would leave the machine (``http(s)``, ``ws(s)``...: blocked, and reported);
* ``control``   a control character in the page text or in the HTML source (a BEL where ``\\a`` was meant);
* ``overflow``  an element wider than the viewport that is not inside a horizontal scroll container,
  or cut off by a container that hides its overflow;
* ``output``    a notebook output a reader should not see: a traceback, a raw ``...Warning:`` line,
  stderr, or a local file path (``/home/...``, ``/tmp/...``, ``site-packages``);
* ``table``     a table wider than the text column (in a scroll box or not), a cell reading ``NaN``/``None``,
  a bare ``0..n-1`` index column;
* ``output`` also: a raw Python dict or list shown as an output;
* ``numbering`` a memoir number captioned twice in the book (on two pages, or twice on one);
* ``numbering`` a figure, table or equation numbered in the memoir's series ("Fig. 18", "Table 3",
  "(12)") that does not carry the memoir's number: a regenerated memoir item is marked by the book's
  ``memoir_numbers`` extension (class ``memoir-figure-23``, ``memoir-table-3``) and must show exactly
  that number; the companion's own items are numbered "Figure C.1", "Table C.1", "(C.1)".

One screenshot per page (the first WIDTHxHEIGHT pixels) goes to DIR, by default ``RUN/browser-check/``
beside the book, with ``report.json``.  Prints one line per problem; exits 1 if there is any, 2 on bad
usage (no such folder, no chromium).
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import queue
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

#: C0 controls but tab, newline and carriage return; DEL; C1 controls.
CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")
#: Requests the browser must never make while checking a book that claims to work offline.
BLOCKED = ["http://*", "https://*", "ws://*", "wss://*", "ftp://*"]
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-extensions", "--disable-default-apps", "--mute-audio", "--hide-scrollbars",
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE localhost",
    "--proxy-server=http://127.0.0.1:9", "--remote-debugging-pipe",
]

#: Runs in the page once it has loaded; resolves to ``{kind: [messages]}``.
PAGE_CHECK_JS = r"""
(async () => {
  const found = {mathjax: [], image: [], control: [], overflow: [], numbering: [], output: [], table: [], memoir: []};
  const describe = (el) => {
    let s = el.tagName.toLowerCase();
    if (el.id) s += '#' + el.id;
    if (typeof el.className === 'string' && el.className.trim()) s += '.' + el.className.trim().split(/\s+/).slice(0, 3).join('.');
    const text = (el.textContent || '').trim().replace(/\s+/g, ' ').slice(0, 60);
    return text ? `${s} "${text}"` : s;
  };
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  if (!document.body) return found;  // e.g. a redirect page
  // MathJax: wait for it to load and typeset (it is loaded with defer/async).
  const hasMath = document.querySelector('.math, span.math, div.math') !== null;
  if (hasMath) {
    for (let i = 0; i < 200 && !(window.MathJax && MathJax.startup && MathJax.startup.promise); i++) await sleep(50);
    if (window.MathJax && MathJax.startup && MathJax.startup.promise) {
      try { await MathJax.startup.promise; } catch (e) { found.mathjax.push('MathJax failed to start: ' + e); }
    } else {
      found.mathjax.push('the page has math but MathJax never loaded');
    }
  }
  for (const el of document.querySelectorAll('mjx-merror, [data-mjx-error], .MathJax_Error')) {
    found.mathjax.push('MathJax error: ' + (el.getAttribute('data-mjx-error') || el.textContent || '').trim().slice(0, 120));
  }
  if (hasMath && window.MathJax) {
    for (const el of document.querySelectorAll('span.math, div.math')) {
      if (!el.querySelector('mjx-container') && /\\\(|\\\[|\$\$/.test(el.textContent)) found.mathjax.push('math left untypeset: ' + describe(el));
    }
  }
  // Images: force lazy ones, then wait for each to settle.
  const images = Array.from(document.images);
  for (const img of images) { if (img.loading === 'lazy') img.loading = 'eager'; }
  await Promise.all(images.map((img) => img.complete ? null : new Promise((r) => {
    img.addEventListener('load', r, {once: true}); img.addEventListener('error', r, {once: true}); setTimeout(r, 5000);
  })));
  for (const img of images) {
    if (!img.complete || img.naturalWidth === 0) found.image.push('image did not load: ' + (img.getAttribute('src') || '(no src)'));
  }
  // Control characters in the text a reader sees (scripts and styles excluded).
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  const control = /[\u0000-\u0008\u000b\u000c\u000e-\u001f\u007f-\u009f]/;
  for (let node = walker.nextNode(); node; node = walker.nextNode()) {
    const parent = node.parentElement;
    if (parent && parent.closest('script, style, noscript')) continue;
    const m = node.data.match(control);
    if (m) found.control.push(`U+${m[0].charCodeAt(0).toString(16).toUpperCase().padStart(4, '0')} in ${describe(parent || document.body)}`);
  }
  // Layout: nothing wider than the viewport outside a horizontal scroll container; nothing cut off.
  const vw = document.documentElement.clientWidth;
  const scrollsX = (cs) => cs.overflowX === 'auto' || cs.overflowX === 'scroll';
  const clipsX = (cs) => cs.overflowX === 'hidden' || cs.overflowX === 'clip';
  const reported = [];
  const article = document.querySelector('main, article, [role=main]') || document.body;
  for (const el of document.body.querySelectorAll('*')) {
    if (reported.some((r) => r.contains(el))) continue;
    const cs = getComputedStyle(el);
    if (cs.display === 'none' || cs.visibility === 'hidden' || cs.position === 'fixed') continue;
    const r = el.getBoundingClientRect();
    if (r.width === 0 || r.height === 0) continue;
    let container = null;
    for (let p = el.parentElement; p && p !== document.documentElement; p = p.parentElement) {
      const ps = getComputedStyle(p);
      if (scrollsX(ps) || clipsX(ps)) { container = {el: p, scrolls: scrollsX(ps)}; break; }
    }
    if (r.right > vw + 1 && !(container && container.el.getBoundingClientRect().right <= vw + 1)) {
      found.overflow.push(`wider than the ${vw}px viewport (right edge ${Math.round(r.right)}px), not in a scroll container: ${describe(el)}`);
      reported.push(el);
    } else if (container && !container.scrolls && article.contains(el) && container.el !== document.body
               && cs.textOverflow !== 'ellipsis' && !el.closest('mjx-container')) {
      const c = container.el.getBoundingClientRect();
      if (r.right > c.right + 2 && r.left < c.right && getComputedStyle(container.el).textOverflow !== 'ellipsis') {
        found.overflow.push(`cut off by ${describe(container.el).slice(0, 60)} (overflow hidden) by ${Math.round(r.right - c.right)}px: ${describe(el)}`);
        reported.push(el);
      }
    }
  }
  // Outputs: tracebacks, raw warnings, stderr and local paths are for the author, not the reader.
  for (const el of document.querySelectorAll('.output.traceback, .output.stderr, div.output.error')) {
    found.output.push('error or stderr output: ' + describe(el));
  }
  const localPath = /(^|[\s"'(=])(\/(home|tmp|root|work|Users|var\/folders)\/[^\s"')<]+|[^\s"'(]*site-packages\/[^\s"')<]*)/;
  const rawWarning = /\b[A-Z]\w*(Warning|Error): /;
  for (const el of document.querySelectorAll('.cell_output, .output')) {
    const text = el.innerText || '';
    const p = text.match(localPath);
    if (p) found.output.push('local path in an output: ' + p[2].slice(0, 100));
    const w = text.match(rawWarning);
    if (w && /Traceback|warn|\.py:\d+/.test(text)) found.output.push('raw warning or error in an output: ' + text.slice(text.indexOf(w[0]), text.indexOf(w[0]) + 100));
  }
  // Raw Python values: a dict or a list printed as the repr a reader cannot use.
  const rawValue = /^\s*(\{\s*['"][^'"]*['"]\s*:|\[\s*['"]|\{\s*\}|\[\s*\])[\s\S]*[\]}]\s*$/;
  for (const el of document.querySelectorAll('.cell_output .output pre, .cell_output .output.text_plain, .cell_output .text_plain')) {
    const text = (el.textContent || '').trim();
    if (rawValue.test(text)) found.output.push('raw dict or list output: ' + text.replace(/\s+/g, ' ').slice(0, 80));
  }
  found.output = Array.from(new Set(found.output));
  // Tables: no wider than the text column (a scroll box does not make a table readable), no NaN/None
  // cells, no bare 0..n-1 index.
  for (const table of document.querySelectorAll('table')) {
    if (table.closest('nav, .bd-sidebar-primary, .bd-sidebar-secondary, .highlight, mjx-container')) continue;
    const cs = getComputedStyle(table);
    if (cs.display === 'none' || cs.visibility === 'hidden') continue;
    const column = table.closest('article, [role=main], main') || document.body;
    const width = table.scrollWidth, room = column.clientWidth;
    if (width > room + 1) found.table.push(`table wider than the ${room}px column (${width}px): ${describe(table)}`);
    const missing = Array.from(table.querySelectorAll('td, th')).filter((c) => /^(NaN|nan|None|<NA>|NaT|null|undefined)$/.test(c.textContent.trim()));
    if (missing.length) found.table.push(`${missing.length} cell(s) read "${missing[0].textContent.trim()}" (a missing value shows as "—" with a note): ${describe(table)}`);
    const rows = Array.from(table.querySelectorAll('tbody tr'));
    const firsts = rows.map((r) => r.firstElementChild);
    if (rows.length >= 2 && firsts.every((c, i) => c && c.tagName === 'TH' && c.textContent.trim() === String(i))) {
      found.table.push(`a bare 0..${rows.length - 1} index column: ${describe(table)}`);
    }
  }
  // Numbering: the memoir's series is a plain number; it must be the memoir's own number.
  const memoirStyle = /^\s*(Fig\.|Figure|Table|Tab\.)\s*(\d+)(?![.\d])/;
  const captions = document.querySelectorAll('span.caption-number, figcaption, caption, .caption');
  const seen = new Set();
  for (const cap of captions) {
    const holder = cap.closest('figure, table, div.figure, div.table, .glue-figure') || cap.parentElement;
    if (seen.has(holder)) continue;
    const m = cap.textContent.match(memoirStyle);
    if (!m) continue;
    seen.add(holder);
    const kind = /^Tab/.test(m[1]) ? 'table' : 'figure';
    let marker = null;
    for (let p = cap; p && p !== document.body; p = p.parentElement) {
      const hit = (typeof p.className === 'string') && p.className.match(/\bmemoir-(figure|table)-(\d+)\b/);
      if (hit) { marker = hit; break; }
    }
    if (marker && marker[1] === kind && marker[2] === m[2]) found.memoir.push(`${kind} ${m[2]}`);
    if (!marker) {
      found.numbering.push(`"${m[0].trim()}" is in the memoir's series but is not a regenerated memoir item: ${describe(holder)}`);
    } else if (marker[1] !== kind || marker[2] !== m[2]) {
      found.numbering.push(`"${m[0].trim()}" captions the memoir's ${marker[1]} ${marker[2]}: ${describe(holder)}`);
    }
  }
  // A caption that says it regenerates a memoir item but is numbered in the companion's series.
  const regenerated = /\b(Table|Figure)\s+(\d+)\s+(regenerated|redrawn|re-run)/;
  for (const num of document.querySelectorAll('span.caption-number')) {
    if (memoirStyle.test(num.textContent)) continue;
    const caption = num.parentElement ? num.parentElement.textContent : '';
    const m = caption.match(regenerated);
    if (m) found.numbering.push(`"${num.textContent.trim()}" captions the memoir's ${m[1]} ${m[2]} ("${m[0]}"): it must carry the memoir's number`);
  }
  for (const eqno of document.querySelectorAll('span.eqno')) {
    const text = eqno.textContent.replace(/\s+/g, '');
    if (/^\(\d+(\.\d+)*\)/.test(text)) found.numbering.push(`equation numbered ${text.match(/^\([\d.]+\)/)[0]}: neither a memoir label like (III.7) nor a companion one like (C.1)`);
  }
  return found;
})()
"""


class BrowserError(RuntimeError):
    """Chromium could not be started or stopped answering."""


class Chromium:
    """A headless Chromium driven through the DevTools protocol on fds 3/4 (``--remote-debugging-pipe``)."""

    def __init__(self, binary: str, width: int, height: int, timeout: float = 60.0):
        self.timeout = timeout
        self.width, self.height = width, height
        self._profile = tempfile.mkdtemp(prefix="kincal-chromium-")
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()

        def wire_pipes():  # runs in the child before exec: the protocol's fixed descriptors 3 and 4
            # Copy both ends out of the way first (either may already be fd 3 or 4), then dup2 onto
            # 3 and 4: dup2 onto another fd makes it inheritable, so both survive the exec.
            read_end, write_end = os.dup(to_chrome_r), os.dup(from_chrome_w)
            os.dup2(read_end, 3)
            os.dup2(write_end, 4)

        self.proc = subprocess.Popen(
            [binary, *CHROMIUM_FLAGS, f"--user-data-dir={self._profile}", f"--window-size={width},{height}", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            preexec_fn=wire_pipes, close_fds=False,  # Python fds are non-inheritable (PEP 446); 3, 4 are dup2-ed
        )
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._messages: queue.Queue = queue.Queue()
        self._stderr: list[bytes] = []
        threading.Thread(target=self._read, daemon=True).start()
        threading.Thread(target=lambda: self._stderr.extend(self.proc.stderr), daemon=True).start()
        self._next_id = 0
        self.events: list[dict] = []
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for method in ("Page.enable", "Runtime.enable", "Log.enable", "Network.enable"):
            self.call(method, session=self.session)
        self.call("Network.setBlockedURLs", {"urls": BLOCKED}, session=self.session)
        self.call("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}, session=self.session)

    def _read(self) -> None:
        buffer = b""
        with os.fdopen(self._from_chrome, "rb", buffering=0) as pipe:
            while chunk := pipe.read(1 << 16):
                buffer += chunk
                *messages, buffer = buffer.split(b"\0")
                for message in messages:
                    self._messages.put(json.loads(message))
        self._messages.put(None)

    def call(self, method: str, params: dict | None = None, *, session: str | None = None) -> dict:
        """Send one command and wait for its answer; events that arrive meanwhile are kept in ``events``."""
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self._to_chrome, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + self.timeout
        while True:
            reply = self._get(deadline, method)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error'].get('message')}")
                return reply.get("result", {})
            if "method" in reply:
                self.events.append(reply)

    def wait_for(self, event: str, deadline: float) -> None:
        """Wait for an event of this session (e.g. ``Page.loadEventFired``)."""
        while True:
            if any(e["method"] == event for e in self.events):
                return
            reply = self._get(deadline, event)
            if "method" in reply:
                self.events.append(reply)

    def _get(self, deadline: float, what: str) -> dict:
        try:
            reply = self._messages.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            raise BrowserError(f"chromium did not answer {what} within {self.timeout:.0f} s") from None
        if reply is None:
            tail = b"".join(self._stderr).decode(errors="replace")[-600:]
            raise BrowserError(f"chromium exited while waiting for {what}: {tail}")
        return reply

    def close(self) -> None:
        try:
            os.write(self._to_chrome, json.dumps({"id": 0, "method": "Browser.close"}).encode() + b"\0")
            self.proc.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        finally:
            os.close(self._to_chrome)
            shutil.rmtree(self._profile, ignore_errors=True)


@dataclass
class PageReport:
    page: str
    problems: dict[str, list[str]] = field(default_factory=dict)
    screenshot: str | None = None
    #: The memoir's items captioned on the page with their own number ("figure 23", "table 3").
    memoir_items: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        return [f"{self.page}: {kind}: {message}" for kind, messages in self.problems.items() for message in messages]


def _console_problems(events: list[dict], session: str) -> list[str]:
    found = []
    for event in events:
        if event.get("sessionId") != session:
            continue
        params = event.get("params", {})
        if event["method"] == "Runtime.exceptionThrown":
            details = params.get("exceptionDetails", {})
            text = details.get("exception", {}).get("description") or details.get("text", "")
            found.append(f"uncaught exception: {text.splitlines()[0] if text else '?'}")
        elif event["method"] == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            args = " ".join(str(a.get("value", a.get("description", ""))) for a in params.get("args", []))
            found.append(f"console.{params['type']}: {args[:200]}")
        elif event["method"] == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            entry = params["entry"]
            found.append(f"{entry.get('source', 'log')} error: {entry.get('text', '')[:160]} {entry.get('url', '')}".rstrip())
    return found


def _network_problems(events: list[dict], session: str) -> list[str]:
    local = ("file:", "data:", "blob:", "about:", "chrome:", "devtools:")
    urls = {e["params"]["requestId"]: e["params"]["request"]["url"] for e in events
            if e.get("sessionId") == session and e["method"] == "Network.requestWillBeSent"}
    found = []
    for request, url in urls.items():
        if not url.startswith(local):
            failed = [e["params"] for e in events if e["method"] == "Network.loadingFailed" and e["params"].get("requestId") == request]
            how = f" ({failed[0].get('blockedReason') or failed[0].get('errorText')})" if failed else ""
            found.append(f"requested {url[:160]}{how}")
    return found


def source_control_characters(text: str) -> list[str]:
    """``"line L: U+XXXX"`` for each control character in an HTML source."""
    return [f"U+{ord(m.group()):04X} in the HTML source, line {text.count(chr(10), 0, m.start()) + 1}"
            for m in CONTROL.finditer(text)]


def check_page(browser: Chromium, html_dir: Path, page: Path, screenshots: Path | None) -> PageReport:
    """Open one page, let it settle, run every check, take its screenshot."""
    name = page.relative_to(html_dir).as_posix()
    report = PageReport(name)
    browser.events.clear()
    browser.call("Page.navigate", {"url": page.resolve().as_uri()}, session=browser.session)
    browser.wait_for("Page.loadEventFired", time.monotonic() + browser.timeout)
    result = browser.call("Runtime.evaluate", {"expression": PAGE_CHECK_JS, "awaitPromise": True, "returnByValue": True},
                          session=browser.session)
    if "exceptionDetails" in result:
        report.problems["check"] = [f"the page check itself failed: {result['exceptionDetails'].get('text')}"]
        found = {}
    else:
        found = result.get("result", {}).get("value", {})
    time.sleep(0.05)  # let late console messages arrive
    browser.call("Runtime.evaluate", {"expression": "0"}, session=browser.session)
    found["console"] = _console_problems(browser.events, browser.session)
    found["network"] = _network_problems(browser.events, browser.session)
    found.setdefault("control", []).extend(source_control_characters(page.read_text(encoding="utf-8", errors="replace")))
    report.memoir_items = found.pop("memoir", [])
    report.problems.update({kind: messages for kind, messages in found.items() if messages})
    if screenshots is not None:
        shot = browser.call("Page.captureScreenshot", {"format": "png"}, session=browser.session)
        target = screenshots / (name.replace("/", "__").removesuffix(".html") + ".png")
        target.write_bytes(base64.b64decode(shot["data"]))
        report.screenshot = str(target)
    return report


def pages_of(html_dir: Path) -> list[Path]:
    """The book's pages: every ``.html`` but Sphinx's search and index pages and the static folders."""
    skip = {"search.html", "genindex.html", "py-modindex.html"}
    return sorted(p for p in html_dir.rglob("*.html")
                  if p.name not in skip and not any(part.startswith("_") for part in p.relative_to(html_dir).parts))


def default_screenshot_dir(html_dir: Path) -> Path:
    """``RUN/browser-check`` for ``RUN/book/_build/html``; else ``HTML_DIR/../browser-check``."""
    parts = html_dir.resolve().parts
    if parts[-3:] == ("book", "_build", "html"):
        return html_dir.resolve().parents[2] / "browser-check"
    return html_dir.resolve().parent / "browser-check"


def find_chromium(explicit: str | None = None) -> str | None:
    for candidate in ([explicit] if explicit else []) + ["chromium", "chromium-browser"]:
        found = shutil.which(candidate) if candidate else None
        if found:
            return found
    return None


def run(html_dir: Path, *, screenshots: Path | None, width: int = 1280, height: int = 2000,
        chromium: str | None = None, pages: list[Path] | None = None) -> list[PageReport]:
    """Check ``pages`` (default: every page of ``html_dir``); return one report per page."""
    binary = find_chromium(chromium)
    if binary is None:
        raise BrowserError("chromium not found: install Debian's chromium package (apt-get install -y chromium)")
    if screenshots is not None:
        screenshots.mkdir(parents=True, exist_ok=True)
    browser = Chromium(binary, width, height)
    try:
        reports = [check_page(browser, html_dir, page, screenshots) for page in (pages or pages_of(html_dir))]
    finally:
        browser.close()
    captioned_twice(reports)
    return reports


def captioned_twice(reports: list[PageReport]) -> None:
    """Add a ``numbering`` problem wherever a memoir number is captioned a second time in the book.

    Each of the memoir's items (Table 3, Figure 23...) is regenerated once, on its page; another
    run of the same chapter captions its counterpart in the companion's series.
    """
    where: dict[str, list[str]] = {}
    for report in reports:
        for item in report.memoir_items:
            where.setdefault(item, []).append(report.page)
    for item, pages in where.items():
        for report in reports:
            if report.page in pages[1:] or (report.page == pages[0] and pages.count(report.page) > 1):
                message = (f"the memoir's {item} is captioned {len(pages)} times in the book "
                           f"({', '.join(dict.fromkeys(pages))}): once, then as a counterpart (Figure C.n)")
                if message not in report.problems.get("numbering", []):
                    report.problems.setdefault("numbering", []).append(message)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("html", type=Path, help="a built book's HTML folder (RUN/book/_build/html)")
    parser.add_argument("--screenshots", type=Path, help="where to save one PNG per page (default: RUN/browser-check)")
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=2000)
    parser.add_argument("--chromium", help="browser binary (default: chromium on PATH)")
    args = parser.parse_args(argv)
    html = args.html
    if not (html / "index.html").is_file():
        print(f"browser_check: {html}: not a built book (no index.html)", file=sys.stderr)
        return 2
    screenshots = args.screenshots or default_screenshot_dir(html)
    try:
        reports = run(html, screenshots=screenshots, width=args.width, height=args.height, chromium=args.chromium)
    except BrowserError as exc:
        print(f"browser_check: {exc}", file=sys.stderr)
        return 2
    lines = [line for r in reports for line in r.lines()]
    (screenshots / "report.json").write_text(json.dumps(
        [{"page": r.page, "problems": r.problems, "screenshot": r.screenshot} for r in reports], indent=1) + "\n",
        encoding="utf-8")
    for line in lines:
        print(f"browser_check: {line}")
    bad = sum(1 for r in reports if r.problems)
    print(f"browser_check: {len(reports)} pages, {bad} with problems, {len(lines)} problems; "
          f"screenshots in {screenshots}")
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main())
