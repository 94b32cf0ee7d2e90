#!/usr/bin/env python3
# The browser for docs/performance.md's "with the view open" benchmark: opens URL (a
# `quadform fly … --view` page) in headless Chromium through chromedriver (WebDriver JSON over
# HTTP, stdlib only), as user `nobody` at nice 19 (as root, Chromium raises itself to nice -8,
# above the simulator's loop), keeps it open SECONDS, and prints the page's frames received and
# their rate. Needs root (runuser) and the Debian packages chromium and chromium-driver.
#   ./scripts/view_watch.py http://127.0.0.1:32596/ 40
import json, os, sys, time, subprocess, urllib.request
os.makedirs("/tmp/quadform-view-watch", exist_ok=True)
os.chown("/tmp/quadform-view-watch", 65534, 65534)
url, seconds = sys.argv[1], float(sys.argv[2])
# Its own process group: killing runuser alone left chromedriver and Chromium running (orphaned,
# still drawing) whenever the session failed to open.
# How the browser is scheduled: nice 19 by default; QF_WATCH_SCHED=idle runs it under
# SCHED_IDLE (`chrt --idle 0`), which the kernel runs only when nothing else wants the core.
SCHED = ["chrt", "--idle", "0"] if os.environ.get("QF_WATCH_SCHED") == "idle" else ["nice", "-n", "19"]
drv = subprocess.Popen(["runuser", "-u", "nobody", "--"] + SCHED + ["chromedriver", "--port=9517"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
time.sleep(1.0)
def call(method, path, body=None):
    req = urllib.request.Request("http://127.0.0.1:9517" + path, method=method,
        data=None if body is None else json.dumps(body).encode(), headers={"Content-Type": "application/json"})
    return json.loads(urllib.request.urlopen(req, timeout=30).read())
try:
    caps = {"capabilities": {"alwaysMatch": {"goog:chromeOptions": {"args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,800", "--user-data-dir=/tmp/quadform-view-watch"]}}}}
    sid = call("POST", "/session", caps)["value"]["sessionId"]
    # wait for the server
    for _ in range(100):
        try:
            urllib.request.urlopen(url, timeout=1); break
        except Exception:
            time.sleep(0.2)
    call("POST", f"/session/{sid}/url", {"url": url})
    t0 = time.time(); f0 = None
    while time.time() - t0 < seconds:
        time.sleep(2.0)
        try:
            v = call("POST", f"/session/{sid}/execute/sync", {"script": "return [window.quadformView.frames_received, window.quadformView.draw_ms, (window.quadformView.drawn||[]).length, window.quadformView.stage]", "args": []})["value"]
        except Exception as e:
            v = str(e)
        if f0 is None and isinstance(v, list): f0 = (time.time(), v[0])
        print(f"{time.time()-t0:6.1f} s {v}", flush=True)
    if f0 and isinstance(v, list):
        print(f"frames/s over the watch: {(v[0]-f0[1])/(time.time()-f0[0]):.1f}")
    call("DELETE", f"/session/{sid}")
finally:
    try:
        os.killpg(drv.pid, 15)
    except ProcessLookupError:
        pass
    drv.wait()
