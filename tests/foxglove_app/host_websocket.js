// The app of this version speaks the Foxglove WebSocket protocol under its former name,
// foxglove.websocket.v1: it offers that name at the handshake and checks that the server
// chose it. The flexlink server (foxglove-sdk) speaks the same protocol under its current
// name, foxglove.sdk.v1, and refuses the former. The page renames the offer on the way out
// and the server's choice on the way in; the app opens its socket in a worker (the
// WorkerSocketAdapter: an "open" message out, an "open" event back), or in the page.
(function () {
  'use strict';
  var FORMER = 'foxglove.websocket.v1';
  var CURRENT = 'foxglove.sdk.v1';

  function renamedOffer(protocols) {
    if (protocols === FORMER) {
      return CURRENT;
    }
    if (Array.isArray(protocols)) {
      return protocols.map(function (p) { return p === FORMER ? CURRENT : p; });
    }
    return protocols;
  }

  var NativeWorker = window.Worker;
  function RenamingWorker(url, options) {
    var worker = new NativeWorker(url, options);
    var post = worker.postMessage.bind(worker);
    worker.postMessage = function (message, transfer) {
      if (message && message.type === 'open' && message.data) {
        message = { type: 'open', data: Object.assign({}, message.data, {
          protocols: renamedOffer(message.data.protocols) }) };
      }
      return transfer === undefined ? post(message) : post(message, transfer);
    };
    var handler = null;
    Object.defineProperty(worker, 'onmessage', {
      get: function () { return handler; },
      set: function (fn) {
        handler = fn;
        NativeWorker.prototype.__lookupSetter__('onmessage').call(worker, function (event) {
          var data = event.data;
          if (data && data.type === 'open' && data.protocol === CURRENT) {
            event = { data: Object.assign({}, data, { protocol: FORMER }), target: worker };
          }
          return fn.call(worker, event);
        });
      },
    });
    return worker;
  }
  RenamingWorker.prototype = NativeWorker.prototype;
  window.Worker = RenamingWorker;

  var NativeWebSocket = window.WebSocket;
  function RenamingWebSocket(url, protocols) {
    var ws = protocols === undefined ? new NativeWebSocket(url)
      : new NativeWebSocket(url, renamedOffer(protocols));
    Object.defineProperty(ws, 'protocol', {
      get: function () {
        var chosen = NativeWebSocket.prototype.__lookupGetter__('protocol').call(ws);
        return chosen === CURRENT ? FORMER : chosen;
      },
    });
    return ws;
  }
  RenamingWebSocket.prototype = NativeWebSocket.prototype;
  ['CONNECTING', 'OPEN', 'CLOSING', 'CLOSED'].forEach(function (name) {
    RenamingWebSocket[name] = NativeWebSocket[name];
  });
  window.WebSocket = RenamingWebSocket;
})();
