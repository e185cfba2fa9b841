// An independent VDA 5050 master control for forkfleet's gateway tests, built on vda-5050-lib (not on forkfleet's
// own models). It validates every message it receives against its own VDA 5050 2.0 schemas.
//
// usage: node master.js BROKER_URL INTERFACE MANUFACTURER SERIAL
// Commands come as JSON lines on stdin:
//   {"cmd": "order", "order": {...headerless order...}}
//   {"cmd": "instant", "actions": [...]}
//   {"cmd": "quit"}
// Events go out as JSON lines on stdout: ready, connection, state, orderProcessed, nodeTraversed,
// edgeTraversed, orderActionState, instantActionState, instantActionError, assigned, failed.
"use strict";

const readline = require("readline");
const { MasterController, Topic } = require("vda-5050-lib");

const [brokerUrl, interfaceName, manufacturer, serialNumber] = process.argv.slice(2);
const agvId = { manufacturer, serialNumber };
const say = (event, data) => process.stdout.write(JSON.stringify({ event, ...data }) + "\n");

const master = new MasterController(
    { interfaceName, transport: { brokerUrl, reconnectPeriod: 500 }, vdaVersion: "2.0.0" },
    { targetAgvs: agvId },
);

async function order(headerless) {
    try {
        const sent = await master.assignOrder(agvId, headerless, {
            onOrderProcessed: (error, byCancelation, active, ctx) =>
                say("orderProcessed", { error: error || null, byCancelation, active, orderId: ctx.order.orderId,
                    orderUpdateId: ctx.order.orderUpdateId }),
            onNodeTraversed: (node) => say("nodeTraversed", { nodeId: node.nodeId, sequenceId: node.sequenceId }),
            onEdgeTraversed: (edge) => say("edgeTraversed", { edgeId: edge.edgeId }),
            onActionStateChanged: (actionState, error) => say("orderActionState", { actionState, error: error || null }),
        });
        say("assigned", { headerId: sent.headerId, orderId: sent.orderId, orderUpdateId: sent.orderUpdateId });
    } catch (error) {
        say("failed", { what: "order", message: String(error) });
    }
}

async function instant(actions) {
    try {
        await master.initiateInstantActions(agvId, { instantActions: actions }, {
            onActionStateChanged: (actionState, error) =>
                say("instantActionState", { actionState, error: error || null }),
            onActionError: (error, action) => say("instantActionError", { error, actionId: action.actionId }),
        });
    } catch (error) {
        say("failed", { what: "instant", message: String(error) });
    }
}

async function main() {
    await master.start();
    master.trackAgvs((subject, state, timestamp) => say("connection", { subject, state, timestamp }));
    await master.subscribe(Topic.State, agvId, (state) => say("state", { state }));
    say("ready", {});
    const lines = readline.createInterface({ input: process.stdin });
    for await (const line of lines) {
        if (!line.trim()) continue;
        const command = JSON.parse(line);
        if (command.cmd === "order") await order(command.order);
        else if (command.cmd === "instant") await instant(command.actions);
        else if (command.cmd === "quit") break;
    }
    await master.stop();
    process.exit(0);
}

main().catch((error) => {
    say("failed", { what: "start", message: String(error) });
    process.exit(1);
});
