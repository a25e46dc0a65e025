// The admin page's delete confirmation. An external script, as the Content-Security-Policy
// allows no inline handler (and an inline onsubmit="confirm(...)" would call the form's
// input named "confirm" instead of window.confirm). The server checks the typed code too.
"use strict";

document.addEventListener("submit", (event) => {
  const form = event.target;
  if (!(form instanceof HTMLFormElement) || !form.classList.contains("delete")) return;
  const code = form.dataset.code;
  const typed = form.elements.namedItem("confirm").value.trim();
  if (typed !== code) {
    event.preventDefault();
    window.alert(`Type the participant's code ${code} to delete them.`);
    return;
  }
  if (!window.confirm(`Delete ${code} and all their answers? This cannot be undone.`)) {
    event.preventDefault();
  }
});
