// Renders the Foxglove app: one data source (Foxglove WebSocket, the URL of ?ds.url=), one
// layout (window.flexlinkLayout, set by the test before the page loads, or ?layout=URL of a
// layout JSON file), settings kept in memory, no sign-in, no telemetry. The page's own
// address is the app's deep link (?ds=foxglove-websocket&ds.url=...&layoutId=flexlink).
(async function () {
  'use strict';
  var query = new URLSearchParams(window.location.search);
  var layoutData = window.flexlinkLayout;
  if (layoutData === undefined && query.get('layout')) {
    layoutData = await (await fetch(query.get('layout'))).json();
  }
  var LAYOUT_ID = 'flexlink';
  var now = new Date().toISOString();
  var layouts = {};
  if (layoutData !== undefined) {
    layouts[LAYOUT_ID] = {
      id: LAYOUT_ID, name: 'flexlink', permission: 'CREATOR_WRITE',
      baseline: { data: layoutData, savedAt: now }, working: undefined, syncInfo: undefined,
    };
  }
  var layoutStorage = {
    list: async function () { return Object.values(layouts); },
    get: async function (namespace, id) { return layouts[id]; },
    put: async function (namespace, layout) { layouts[layout.id] = layout; return layout; },
    delete: async function (namespace, id) { delete layouts[id]; },
    importLayouts: async function () {},
    migrateUnnamespacedLayouts: async function () {},
  };
  var settings = {
    colorScheme: 'light', timezone: 'UTC', 'telemetry.telemetryEnabled': false,
    'telemetry.crashReportingEnabled': false, 'updates.enabled': false,
    hideSignInPrompt: true, launchPreference: 'web', 'ui.open-dialog-startup': false,
    messageRate: 60,
  };
  var listeners = {};
  var appConfiguration = {
    get: function (key) { return settings[key]; },
    set: async function (key, value) {
      settings[key] = value;
      (listeners[key] || []).forEach(function (cb) { cb(value); });
    },
    addChangeListener: function (key, cb) { (listeners[key] = listeners[key] || []).push(cb); },
    removeChangeListener: function (key, cb) {
      listeners[key] = (listeners[key] || []).filter(function (c) { return c !== cb; });
    },
  };
  // The app reads the layout's id from the window's address, the source from its deep link.
  if (!query.get('ds')) {
    query.set('ds', 'foxglove-websocket');
  }
  if (!query.get('ds.url')) {
    query.set('ds.url', 'ws://127.0.0.1:8765');
  }
  if (layoutData !== undefined) {
    query.set('layoutId', LAYOUT_ID);
  }
  window.history.replaceState(null, '', window.location.pathname + '?' + query.toString());
  var deepLink = window.location.href;
  await window.initI18n();
  window.ReactDOM.render(window.React.createElement(window.App, {
    deepLinks: [deepLink],
    appConfiguration: appConfiguration,
    dataSources: [new window.FoxgloveWebSocketDataSourceFactory()],
    layoutStorage: layoutStorage,
    extensionLoaders: [],
    enableLaunchPreferenceScreen: false,
    enableGlobalCss: true,
  }), document.getElementById('root'));
  window.flexlinkAppRendered = true;
})().catch(function (error) {
  window.flexlinkAppError = String(error && error.stack || error);
  console.error(error);
});
