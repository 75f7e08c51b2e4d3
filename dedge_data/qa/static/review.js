/* Keep / exclude decisions in the dedge QA report (docs/qa.md, "From the report to training").
   Works from file:// with no server and asks the network for nothing: the decisions live in this
   page and in localStorage, keyed by the report folder and the manifest's sha256, so a reload keeps
   them; "save review file" downloads them as a review file (format dedge-qa-review, version 1).
   The page starts with the decisions of `dedge qa --review FILE` (#review-data); a decision made
   here later (its "when") wins over the file's. Panels past the first hundred wait as text in a
   placeholder (div.pending) and are drawn when scrolled near, reached with j / k, or linked to. */
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("review-data").textContent);
  var storeKey = "dedge-qa-review:" + data.manifest_sha256 + ":" + data.report;
  var whoKey = "dedge-qa-reviewer";
  var panels = Array.prototype.slice.call(document.querySelectorAll("#samples [data-key]"));
  var byKey = new Map(panels.map(function (p) { return [p.dataset.key, p]; }));
  var position = new Map(panels.map(function (p, i) { return [p.dataset.key, i]; }));
  var observer = "IntersectionObserver" in window ? new IntersectionObserver(function (entries) {
    entries.forEach(function (e) { if (e.isIntersecting) draw(e.target); });
  }, {rootMargin: "1500px 0px"}) : null;
  var rows = new Map();
  document.querySelectorAll(".overview-table tr[data-key]").forEach(function (r) { rows.set(r.dataset.key, r); });
  var bar = {counts: document.getElementById("review-counts"), filter: document.getElementById("review-filter"),
             who: document.getElementById("review-who"), save: document.getElementById("review-save"),
             keys: document.getElementById("review-keys"), help: document.getElementById("review-help")};
  var state = new Map();   // key -> {decision, note, who, when}
  var current = null;      // the panel the keys act on
  var storage = "kept in this browser";
  var savedAt = "";

  function entry(d) {
    return {decision: d.decision || "undecided", note: d.note || "", who: d.who || null, when: d.when || null};
  }

  function load() {
    data.decisions.forEach(function (d) { state.set(d.key, entry(d)); });
    try {
      var stored = JSON.parse(window.localStorage.getItem(storeKey) || "{}");
      Object.keys(stored).forEach(function (key) {
        var mine = entry(stored[key]), theirs = state.get(key);
        if (!theirs || !theirs.when || (mine.when && mine.when >= theirs.when)) state.set(key, mine);
      });
      bar.who.value = window.localStorage.getItem(whoKey) || "";
    } catch (err) {
      storage = "not kept in this browser (no local storage): save the file";
    }
  }

  function persist() {
    try {
      var all = {};
      state.forEach(function (s, key) { all[key] = s; });
      window.localStorage.setItem(storeKey, JSON.stringify(all));
    } catch (err) {
      storage = "not kept in this browser (no local storage): save the file";
    }
  }

  function decisionOf(key) {
    var s = state.get(key);
    return s ? s.decision : "undecided";
  }

  function paint(key) {
    var s = state.get(key), decision = decisionOf(key), panel = byKey.get(key), row = rows.get(key);
    if (row) row.dataset.decision = decision;
    if (!panel) return;
    panel.dataset.decision = decision;
    panel.querySelectorAll("button[data-decision]").forEach(function (b) {
      b.setAttribute("aria-pressed", String(b.dataset.decision === decision));
    });
    var note = panel.querySelector("input.note");
    if (note && note !== document.activeElement) note.value = s ? s.note : "";
  }

  function stamp(key, change) {
    var s = entry(state.get(key) || {});
    Object.keys(change).forEach(function (name) { s[name] = change[name]; });
    s.who = bar.who.value.trim() || null;
    s.when = new Date().toISOString();
    state.set(key, s);
    paint(key);
    persist();
    counts();
  }

  function decide(key, decision, toggle) {
    stamp(key, {decision: toggle && decisionOf(key) === decision ? "undecided" : decision});
  }

  function matches(panel, filter) {
    var s = state.get(panel.dataset.key);
    if (filter === "all") return true;
    if (filter === "flagged") return panel.classList.contains("flag");
    if (filter === "noted") return !!(s && s.note);
    return decisionOf(panel.dataset.key) === filter;
  }

  function applyFilter() {
    var filter = bar.filter.value;
    panels.forEach(function (p) {
      p.hidden = !matches(p, filter);
      var row = rows.get(p.dataset.key);
      if (row) row.hidden = p.hidden;
    });
    if (current && current.hidden) setCurrent(null, false);
    counts();
  }

  function counts() {
    var n = {exclude: 0, keep: 0, undecided: 0}, elsewhere = 0, shown = 0;
    panels.forEach(function (p) { n[decisionOf(p.dataset.key)] += 1; if (!p.hidden) shown += 1; });
    state.forEach(function (s, key) { if (!byKey.has(key) && (s.decision !== "undecided" || s.note)) elsewhere += 1; });
    var text = n.exclude + " excluded · " + n.keep + " kept · " + n.undecided + " undecided of " + panels.length +
               " panels";
    if (elsewhere) text += " · " + elsewhere + " earlier decision(s) on samples not shown, saved with the rest";
    if (bar.filter.value !== "all") text += " · " + shown + " shown by the filter";
    bar.counts.textContent = text + " · " + storage + (savedAt ? " · saved " + savedAt : "");
  }

  function draw(item) {   // a placeholder becomes its panel; a panel stays as it is
    if (!item || !item.classList.contains("pending")) return item;
    var key = item.dataset.key, hidden = item.hidden;
    item.insertAdjacentHTML("afterend", item.querySelector("script").textContent);
    var panel = item.nextElementSibling;
    if (observer) observer.unobserve(item);
    item.remove();
    panel.hidden = hidden;
    panel.querySelectorAll(".figures b, figcaption").forEach(function (el) {   // tooltips, kept once in #review-data
      if (data.terms[el.textContent]) el.title = data.terms[el.textContent];
    });
    panels[position.get(key)] = panel;
    byKey.set(key, panel);
    paint(key);
    return panel;
  }

  function drawRows() {   // the next chunk of overview rows, while the box is scrolled near its end
    var chunk = document.querySelector(".overview script[type='text/x-dedge-rows']");
    var more = document.querySelector(".overview .more-rows");
    if (!chunk || !more) return;
    var body = document.getElementById("overview-rows"), before = body.rows.length;
    body.insertAdjacentHTML("beforeend", chunk.textContent);
    chunk.remove();
    Array.prototype.slice.call(body.rows, before).forEach(function (row) {
      rows.set(row.dataset.key, row);
      paint(row.dataset.key);
      var panel = byKey.get(row.dataset.key);
      row.hidden = !!(panel && panel.hidden);
    });
    var left = document.querySelectorAll(".overview script[type='text/x-dedge-rows']").length;
    if (!left) { more.remove(); return; }
    more.textContent = "more rows: scroll on";
    if (rowObserver) {
      rowObserver.unobserve(more);
      rowObserver.observe(more);   // a fresh callback: draws again while still in view
    }
  }

  function drawTarget() {   // a link (#s0123) to a panel not drawn yet
    var target = location.hash && document.getElementById(location.hash.slice(1));
    if (target && target.classList.contains("pending")) draw(target).scrollIntoView({block: "start"});
  }

  function setCurrent(panel, scroll) {
    if (current) current.classList.remove("current");
    panel = draw(panel);
    current = panel;
    if (!panel) return;
    panel.classList.add("current");
    if (scroll) panel.scrollIntoView({block: "start"});
  }

  function visible() {
    return panels.filter(function (p) { return !p.hidden; });
  }

  function onScreen(list) {   // the first panel whose bottom is below the sticky bar
    var top = bar.counts.parentNode.getBoundingClientRect().bottom;
    for (var i = 0; i < list.length; i += 1) if (list[i].getBoundingClientRect().bottom > top + 8) return list[i];
    return list[list.length - 1] || null;
  }

  function ensureCurrent() {
    if (!current) setCurrent(onScreen(visible()), false);
    return current;
  }

  function move(step) {
    var list = visible(), i = current ? list.indexOf(current) : -1;
    if (!list.length) return;
    if (i < 0) setCurrent(onScreen(list), true);
    else setCurrent(list[Math.min(list.length - 1, Math.max(0, i + step))], true);
  }

  function reviewFile() {
    var keys = panels.map(function (p) { return p.dataset.key; });
    state.forEach(function (s, key) { if (!byKey.has(key)) keys.push(key); });
    var decisions = [];
    keys.forEach(function (key) {
      var s = state.get(key);
      if (!s || (s.decision === "undecided" && !s.note)) return;
      decisions.push({key: key, decision: s.decision, note: s.note, who: s.who, when: s.when});
    });
    return {format: data.format, version: data.version, report: data.report, shards: data.shards,
            manifest_sha256: data.manifest_sha256, saved: new Date().toISOString(), decisions: decisions};
  }

  function save() {
    var blob = new Blob([JSON.stringify(reviewFile(), null, 1) + "\n"], {type: "application/json"});
    var link = document.createElement("a");
    var folder = data.report.split(/[\\/]/).filter(Boolean).pop() || "report";
    link.href = URL.createObjectURL(blob);
    link.download = "review-" + folder.replace(/[^\w.-]+/g, "_") + ".json";
    document.body.appendChild(link);
    link.click();
    link.remove();
    setTimeout(function () { URL.revokeObjectURL(link.href); }, 60000);
    savedAt = new Date().toLocaleTimeString();
    counts();
  }

  function cycleFilter() {
    var options = bar.filter.options;
    bar.filter.selectedIndex = (bar.filter.selectedIndex + 1) % options.length;
    applyFilter();
  }

  function toggleHelp() {
    bar.help.hidden = !bar.help.hidden;
    bar.keys.setAttribute("aria-expanded", String(!bar.help.hidden));
  }

  function onKey(e) {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    var target = e.target;
    if (target.matches && target.matches("input, select, textarea")) {
      if (e.key === "Escape" || (e.key === "Enter" && target.classList.contains("note"))) {
        target.blur();
        e.preventDefault();
      }
      return;
    }
    var panel;
    switch (e.key) {
      case "j": move(1); break;
      case "k": move(-1); break;
      case "x": case "o": case "u":
        panel = ensureCurrent();
        if (!panel) return;
        decide(panel.dataset.key, {x: "exclude", o: "keep", u: "undecided"}[e.key], false);
        if (e.key !== "u") move(1);
        break;
      case "n":
        panel = ensureCurrent();
        if (panel) panel.querySelector("input.note").focus();
        break;
      case "f": cycleFilter(); break;
      case "s": save(); break;
      case "?": toggleHelp(); break;
      default: return;
    }
    e.preventDefault();
  }

  function onClick(e) {
    var panel = e.target.closest("section.sample[data-key]");
    var button = e.target.closest("button[data-decision]");
    if (panel) setCurrent(panel, false);
    if (panel && button) decide(panel.dataset.key, button.dataset.decision, true);
  }

  function onNote(e) {
    var panel = e.target.classList.contains("note") && e.target.closest("section.sample[data-key]");
    if (panel) stamp(panel.dataset.key, {note: e.target.value});
  }

  load();
  state.forEach(function (s, key) { paint(key); });
  counts();
  panels.forEach(function (p) {
    if (!p.classList.contains("pending")) return;
    if (observer) observer.observe(p); else draw(p);
  });
  var moreRows = document.querySelector(".overview .more-rows");
  var rowObserver = moreRows && "IntersectionObserver" in window ? new IntersectionObserver(function (entries) {
    if (entries.some(function (e) { return e.isIntersecting; })) drawRows();
  }, {root: moreRows.parentNode, rootMargin: "400px 0px"}) : null;
  if (rowObserver) rowObserver.observe(moreRows);
  else while (document.querySelector(".overview .more-rows")) drawRows();
  window.addEventListener("hashchange", drawTarget);
  drawTarget();
  document.addEventListener("keydown", onKey);
  document.addEventListener("click", onClick);
  document.addEventListener("input", onNote);
  bar.filter.addEventListener("change", applyFilter);
  bar.save.addEventListener("click", save);
  bar.keys.addEventListener("click", toggleHelp);
  bar.who.addEventListener("change", function () {
    try { window.localStorage.setItem(whoKey, bar.who.value.trim()); } catch (err) { /* kept for this visit only */ }
  });
}());
