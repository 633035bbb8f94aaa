// Every table sorts by the column whose header is clicked (a second click reverses): a
// cell's data-value is its number, else its text, compared as a number when it reads as one.
(function () {
  function key(cell) {
    var v = cell.getAttribute("data-value");
    if (v === null) { v = cell.textContent.trim(); }
    var n = parseFloat(v);
    return isNaN(n) ? v.toLowerCase() : n;
  }
  function compare(x, y) {
    if (typeof x !== typeof y) { x = String(x); y = String(y); }
    return x < y ? -1 : (x > y ? 1 : 0);
  }
  Array.prototype.forEach.call(document.querySelectorAll("table"), function (table) {
    var body = table.tBodies[0];
    // a table with two header rows (the robustness pivot) has no one column per header
    if (!table.tHead || !body || table.tHead.rows.length > 1) { return; }
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, i) {
      th.classList.add("sortable");
      th.title = "sort by this column";
      th.addEventListener("click", function () {
        var up = th.getAttribute("aria-sort") !== "ascending";
        Array.prototype.forEach.call(th.parentNode.cells, function (c) {
          c.removeAttribute("aria-sort");
        });
        th.setAttribute("aria-sort", up ? "ascending" : "descending");
        var rows = Array.prototype.slice.call(body.rows);
        rows.sort(function (a, b) {
          return compare(key(a.cells[i]), key(b.cells[i])) * (up ? 1 : -1);
        });
        rows.forEach(function (r) { body.appendChild(r); });
      });
    });
  });
  // A picture that did not load (its file moved or deleted since the report) is said at the
  // top of the page; data-broken-images counts them (0 when every picture loaded).
  window.addEventListener("load", function () {
    var broken = Array.prototype.filter.call(document.images, function (img) {
      return !img.complete || img.naturalWidth === 0;
    });
    document.body.setAttribute("data-broken-images", String(broken.length));
    // tables wider than the window (scrolling sideways): data-wide-tables counts Table I's
    var wide = Array.prototype.filter.call(
      document.querySelectorAll("table.table1, table.table1-record"), function (t) {
        return t.scrollWidth > t.clientWidth + 1 || t.getBoundingClientRect().right >
          document.documentElement.clientWidth + 1;
      });
    document.body.setAttribute("data-wide-tables", String(wide.length));
    if (broken.length) {
      var p = document.getElementById("broken-images");
      p.textContent = broken.length + " picture(s) missing: " + broken.map(function (img) {
        return img.getAttribute("src");
      }).join(", ") + " (run vgpa report --html again)";
      p.hidden = false;
    }
  });
})();
